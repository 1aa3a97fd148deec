//! The index-to-world maps that the readers accept: the axis-aligned linear maps, with a
//! scale and a translation per axis. A map that rotates, shears or projects is refused with
//! [`VdbError::Unsupported`].

use super::VdbError;
use super::error::unsupported;
use super::raw::IndexToWorld;

/// The map of a 4x4 matrix in OpenVDB's row-vector convention (`world = [i j k 1] M`, the
/// translation in the last row), if it is axis-aligned: every off-diagonal entry of the
/// upper 3x3 block zero and the last column `(0, 0, 0, 1)`.
pub(super) fn from_row_matrix(m: [[f64; 4]; 4]) -> Result<IndexToWorld, VdbError> {
    if m[0][3] != 0.0 || m[1][3] != 0.0 || m[2][3] != 0.0 || m[3][3] != 1.0 {
        return Err(unsupported("projective transform"));
    }
    let off_diagonal = (0..3).any(|i| (0..3).any(|j| i != j && m[i][j] != 0.0));
    if off_diagonal {
        return Err(unsupported("rotated transform"));
    }
    Ok(IndexToWorld {
        scale: [m[0][0], m[1][1], m[2][2]],
        translation: [m[3][0], m[3][1], m[3][2]],
    })
}

/// The map of a 3x3 matrix in NanoVDB's column-vector convention (`world = M ijk + t`, `M`
/// row-major) and a translation, if `M` is diagonal.
pub(super) fn from_column_matrix(m: [f64; 9], t: [f64; 3]) -> Result<IndexToWorld, VdbError> {
    let rows = [
        [m[0], m[3], m[6], 0.0],
        [m[1], m[4], m[7], 0.0],
        [m[2], m[5], m[8], 0.0],
        [t[0], t[1], t[2], 1.0],
    ];
    from_row_matrix(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagonal_maps_are_read_and_others_refused() {
        let mut m = [[0.0; 4]; 4];
        m[0][0] = 0.5;
        m[1][1] = 0.25;
        m[2][2] = 2.0;
        m[3] = [1.5, -2.0, 3.25, 1.0];
        let map = from_row_matrix(m).unwrap();
        assert_eq!(map.scale, [0.5, 0.25, 2.0]);
        assert_eq!(map.translation, [1.5, -2.0, 3.25]);
        let col = from_column_matrix(
            [0.5, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 2.0],
            [1.5, -2.0, 3.25],
        );
        assert_eq!(col.unwrap(), map);
        m[0][1] = 0.1;
        match from_row_matrix(m) {
            Err(VdbError::Unsupported { feature }) => assert_eq!(feature, "rotated transform"),
            other => panic!("{other:?}"),
        }
        m[0][1] = 0.0;
        m[2][3] = 0.1;
        assert!(matches!(
            from_row_matrix(m),
            Err(VdbError::Unsupported { .. })
        ));
    }
}
