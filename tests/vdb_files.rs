//! The VDB readers against what the real OpenVDB reads from the same files
//! (tests/data/vdb/, written by `sh scripts/vdb_fixtures.sh`), and against truncated,
//! mutated and hostile files.

use nulltrack::medium::{
    __vdb_grid_names_for_tests, __vdb_read_for_tests, __vdb_read_vec3_for_tests, VdbError,
    VdbReadForTests,
};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

// ---- A per-thread count of the bytes allocated, to bound what a read allocates. ----

struct Counting;

thread_local! {
    static LIVE: Cell<usize> = const { Cell::new(0) };
    static PEAK: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grow(layout.size());
        }
        p
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            grow(layout.size());
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        let _ = LIVE.try_with(|l| l.set(l.get().saturating_sub(layout.size())));
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            let _ = LIVE.try_with(|l| l.set(l.get().saturating_sub(layout.size())));
            grow(new_size);
        }
        p
    }
}

fn grow(n: usize) {
    let _ = LIVE.try_with(|l| {
        let v = l.get() + n;
        l.set(v);
        let _ = PEAK.try_with(|p| p.set(p.get().max(v)));
    });
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// `f()` and the most bytes it had allocated at once on this thread.
fn peak_of<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.with(|l| l.get());
    PEAK.with(|p| p.set(base));
    let out = f();
    (out, PEAK.with(|p| p.get()) - base)
}

// ---- Fixtures and OpenVDB's expectations. ----

/// A fixture's bytes (packed fixtures, `NAME.zlib`, inflated).
fn fixture(name: &str) -> Vec<u8> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/vdb/");
    if let Ok(b) = std::fs::read(format!("{dir}{name}")) {
        return b;
    }
    let packed =
        std::fs::read(format!("{dir}{name}.zlib")).unwrap_or_else(|e| panic!("{name}: {e}"));
    miniz_oxide::inflate::decompress_to_vec_zlib(&packed).expect("a packed fixture inflates")
}

#[derive(Default)]
struct Expected {
    background: u32,
    leaves: usize,
    tiles_count: usize,
    scale: [f64; 3],
    translation: [f64; 3],
    tiles: Vec<([i32; 3], u32, u32, bool)>,
    leaf_hashes: Vec<([i32; 3], u64)>,
    voxels: Vec<([i32; 3], u32)>,
    trilinear: Vec<([f64; 3], f64)>,
}

/// expected.txt by (file, grid).
fn expected() -> BTreeMap<(String, String), Expected> {
    let text = String::from_utf8(fixture("expected.txt")).unwrap();
    let mut out: BTreeMap<(String, String), Expected> = BTreeMap::new();
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<&str> = line.split_whitespace().collect();
        let e = out.entry((f[1].to_string(), f[2].to_string())).or_default();
        let int = |s: &str| s.parse::<i32>().unwrap();
        let hex = |s: &str| u32::from_str_radix(s, 16).unwrap();
        let vec3 = |s: &str| -> [f64; 3] {
            let v: Vec<f64> = s.split(',').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        };
        match f[0] {
            "grid" => {
                for kv in &f[3..] {
                    let (k, v) = kv.split_once('=').unwrap();
                    match k {
                        "type" => assert_eq!(v, "float"),
                        "background" => e.background = hex(v),
                        "leaves" => e.leaves = v.parse().unwrap(),
                        "tiles" => e.tiles_count = v.parse().unwrap(),
                        "scale" => e.scale = vec3(v),
                        "translation" => e.translation = vec3(v),
                        _ => {}
                    }
                }
            }
            "tile" => e.tiles.push((
                [int(f[3]), int(f[4]), int(f[5])],
                f[6].parse().unwrap(),
                hex(f[7]),
                f[8] == "1",
            )),
            "leaf" => e.leaf_hashes.push((
                [int(f[3]), int(f[4]), int(f[5])],
                u64::from_str_radix(f[6], 16).unwrap(),
            )),
            "voxel" => e
                .voxels
                .push(([int(f[3]), int(f[4]), int(f[5])], hex(f[6]))),
            "trilinear" => e.trilinear.push((
                [
                    f[3].parse().unwrap(),
                    f[4].parse().unwrap(),
                    f[5].parse().unwrap(),
                ],
                f[6].parse().unwrap(),
            )),
            other => panic!("unknown line {other}"),
        }
    }
    out
}

/// FNV-1a (64 bits) of the values' f32 bits, little-endian (as the fixture script).
fn fnv1a(values: &[f32]) -> u64 {
    let mut h = 0xcbf29ce484222325u64;
    for v in values {
        for b in v.to_bits().to_le_bytes() {
            h = (h ^ b as u64).wrapping_mul(0x100000001b3);
        }
    }
    h
}

/// Check grid `g`, read from `file`, against OpenVDB's expectations `e`.
fn check(file: &str, g: &VdbReadForTests, e: &Expected) {
    let at = format!("{file} {}", g.name);
    assert_eq!(g.background.to_bits(), e.background, "{at}: background");
    assert_eq!(g.scale, e.scale, "{at}: scale");
    assert_eq!(g.translation, e.translation, "{at}: translation");
    let tiles: Vec<_> = g
        .tiles
        .iter()
        .map(|&(o, l, v, a)| (o, l, v.to_bits(), a))
        .collect();
    assert_eq!(tiles.len(), e.tiles_count, "{at}: tile count");
    assert_eq!(tiles, e.tiles, "{at}: tiles");
    assert_eq!(g.leaves.len(), e.leaves, "{at}: leaf count");
    let hashes: Vec<_> = g.leaves.iter().map(|(o, v)| (*o, fnv1a(&v[..]))).collect();
    assert_eq!(hashes, e.leaf_hashes, "{at}: leaves");
    assert!(e.voxels.len() > 50);
    for &(ijk, bits) in &e.voxels {
        assert_eq!(g.value(ijk).to_bits(), bits, "{at}: voxel {ijk:?}");
    }
    for &(p, want) in &e.trilinear {
        let b = p.map(|c| c.floor());
        let f = [0, 1, 2].map(|a| p[a] - b[a]);
        let mut v = 0.0;
        for corner in 0..8 {
            let d = [corner >> 2 & 1, corner >> 1 & 1, corner & 1];
            let w: f64 = (0..3)
                .map(|a| if d[a] == 1 { f[a] } else { 1.0 - f[a] })
                .product();
            let ijk = [0, 1, 2].map(|a| b[a] as i32 + d[a]);
            v += w * g.value(ijk) as f64;
        }
        // The same sum of the same f32 values: equal but for the order of rounding.
        assert!(
            (v - want).abs() <= 1e-12 * want.abs().max(1.0),
            "{at}: trilinear {p:?}: {v} vs {want}"
        );
    }
}

fn read(file: &str, bytes: &[u8], name: &str) -> VdbReadForTests {
    __vdb_read_for_tests(bytes, Some(name)).unwrap_or_else(|e| panic!("{file} {name}: {e}"))
}

/// Files holding the same grids as the expectations' file.
const VARIANTS: [(&str, &str); 9] = [
    ("cloud_blosc_nomask.vdb", "cloud_blosc.vdb"),
    ("cloud_zip.vdb", "cloud_blosc.vdb"),
    ("cloud_zip_nomask.vdb", "cloud_blosc.vdb"),
    ("cloud_mask.vdb", "cloud_blosc.vdb"),
    ("cloud_half_zip.vdb", "cloud_half.vdb"),
    ("cloud_zip.nvdb", "cloud_blosc.vdb"),
    ("cloud_blosc.nvdb", "cloud_blosc.vdb"),
    ("small.nvdb", "small_none.vdb"),
    ("transforms_zip.nvdb", "transforms.vdb"),
];

#[test]
fn every_fixture_reads_what_openvdb_reads() {
    let expected = expected();
    assert_eq!(expected.len(), 15);
    let mut checked = 0;
    for ((file, grid), e) in &expected {
        let files = std::iter::once(file.as_str())
            .chain(VARIANTS.iter().filter(|v| v.1 == file).map(|v| v.0));
        for f in files {
            let bytes = fixture(f);
            check(f, &read(f, &bytes, grid), e);
            checked += 1;
        }
    }
    assert_eq!(checked, 15 + 3 * 6 + 2 + 1 + 4);
}

#[test]
fn openvdb_and_nanovdb_give_the_same_grids() {
    for (nano, open) in VARIANTS.iter().filter(|v| v.0.ends_with(".nvdb")) {
        let (nb, ob) = (fixture(nano), fixture(open));
        let names = __vdb_grid_names_for_tests(&nb).unwrap();
        assert!(!names.is_empty());
        for (name, ty) in names {
            assert_eq!(ty, "float");
            let (n, o) = (read(nano, &nb, &name), read(open, &ob, &name));
            let bits = |g: &VdbReadForTests| {
                (
                    g.background.to_bits(),
                    g.tiles
                        .iter()
                        .map(|t| (t.0, t.1, t.2.to_bits(), t.3))
                        .collect::<Vec<_>>(),
                    g.leaves
                        .iter()
                        .map(|l| (l.0, l.1.iter().map(|v| v.to_bits()).collect::<Vec<_>>()))
                        .collect::<Vec<_>>(),
                )
            };
            assert_eq!(bits(&n), bits(&o), "{nano} vs {open}: {name}");
            assert_eq!(n, o, "{nano} vs {open}: {name}");
        }
    }
}

fn feature(r: Result<VdbReadForTests, VdbError>) -> String {
    match r {
        Err(VdbError::Unsupported { feature }) => feature,
        other => panic!("expected Unsupported, got {other:?}"),
    }
}

#[test]
fn grids_are_chosen_by_name_density_or_the_only_float_grid() {
    let cloud = fixture("cloud_blosc.vdb");
    let names = __vdb_grid_names_for_tests(&cloud).unwrap();
    let mut sorted: Vec<_> = names.iter().map(|n| n.0.as_str()).collect();
    sorted.sort();
    assert_eq!(sorted, ["density", "density_instance", "temperature"]);
    assert!(names.iter().all(|n| n.1 == "Tree_float_5_4_3"));
    assert_eq!(__vdb_read_for_tests(&cloud, None).unwrap().name, "density");
    let half = __vdb_grid_names_for_tests(&fixture("cloud_half.vdb")).unwrap();
    assert!(half.iter().all(|n| n.1 == "Tree_float_5_4_3"));

    let two = fixture("two_floats.vdb");
    match __vdb_read_for_tests(&two, None) {
        Err(VdbError::AmbiguousGrid { mut float_grids }) => {
            float_grids.sort();
            assert_eq!(float_grids, ["a", "b"]);
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(read("two_floats.vdb", &two, "b").name, "b");
    match __vdb_read_for_tests(&two, Some("c")) {
        Err(VdbError::NoSuchGrid { name, available }) => {
            assert_eq!(name, "c");
            assert_eq!(available.len(), 2);
        }
        other => panic!("{other:?}"),
    }

    let mixed = fixture("mixed.vdb");
    assert_eq!(__vdb_read_for_tests(&mixed, None).unwrap().name, "smoke");
    assert!(feature(__vdb_read_for_tests(&mixed, Some("velocity"))).contains("Vec3 grid"));

    let mixed = fixture("mixed_zip.nvdb");
    let names = __vdb_grid_names_for_tests(&mixed).unwrap();
    assert_eq!(names.len(), 2);
    assert!(names.contains(&("velocity".to_string(), "Vec3f".to_string())));
    let smoke = __vdb_read_for_tests(&mixed, None).unwrap();
    assert_eq!(smoke, read("mixed.vdb", &fixture("mixed.vdb"), "smoke"));
    assert!(feature(__vdb_read_for_tests(&mixed, Some("velocity"))).contains("Vec3 grid"));

    let fp16 = fixture("fp16_zip.nvdb");
    assert!(matches!(
        __vdb_read_for_tests(&fp16, None),
        Err(VdbError::NoFloatGrid { .. })
    ));
    assert!(feature(__vdb_read_for_tests(&fp16, Some("smoke"))).contains("Float16"));

    let vec3 = fixture("vec3.vdb");
    match __vdb_read_for_tests(&vec3, None) {
        Err(VdbError::NoFloatGrid { available }) => assert_eq!(available.len(), 2),
        other => panic!("{other:?}"),
    }
    assert!(feature(__vdb_read_for_tests(&vec3, Some("mask"))).contains("bool grid"));

    let nano = fixture("transforms_zip.nvdb");
    match __vdb_read_for_tests(&nano, None) {
        Err(VdbError::AmbiguousGrid { float_grids }) => assert_eq!(float_grids.len(), 4),
        other => panic!("{other:?}"),
    }
}

#[test]
fn unsupported_files_are_refused_by_name() {
    assert_eq!(
        feature(__vdb_read_for_tests(&fixture("rotated.vdb"), None)),
        "rotated transform"
    );
    assert_eq!(
        feature(__vdb_read_for_tests(&fixture("frustum.vdb"), None)),
        "frustum transform"
    );
    for junk in [&b""[..], b"hello, world", &[0u8; 64]] {
        assert!(matches!(
            __vdb_read_for_tests(junk, None),
            Err(VdbError::NotVdb)
        ));
    }
    // An older file format version.
    let mut old = fixture("two_floats.vdb");
    old[8..12].copy_from_slice(&220u32.to_le_bytes());
    assert!(feature(__vdb_read_for_tests(&old, Some("a"))).contains("too old"));
    // Another NanoVDB major version.
    let mut nano = fixture("transforms_zip.nvdb");
    nano[8..12].copy_from_slice(&(31u32 << 21).to_le_bytes());
    assert!(feature(__vdb_read_for_tests(&nano, Some("scale"))).contains("NanoVDB version 31"));
}

fn map_bytes(kind: &str, values: &[f64]) -> Vec<u8> {
    let mut b = (kind.len() as u32).to_le_bytes().to_vec();
    b.extend_from_slice(kind.as_bytes());
    for v in values {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b
}

#[test]
fn translation_and_diagonal_affine_maps_are_read() {
    // OpenVDB simplifies every map pyopenvdb makes, so these two come from other writers:
    // here spliced into files OpenVDB wrote.
    let small = fixture("small_none.vdb");
    let uniform = read("small_none.vdb", &small, "density");
    assert_eq!(uniform.scale, [0.25; 3]);
    let t = [1.5, -2.0, 3.125];
    // The old map: its type name, then six vectors (the translation first).
    let name = map_bytes("UniformScaleTranslateMap", &t);
    let at = small
        .windows(name.len())
        .position(|w| w == name)
        .expect("the map");
    let old_len = 4 + 24 + 6 * 24;
    let new = map_bytes("TranslationMap", &t);
    let delta = (old_len - new.len()) as i64;
    let mut b = [&small[..at], &new[..], &small[at + old_len..]].concat();
    // The descriptor's block and end offsets move with the bytes after the map.
    let count_at = openvdb_grid_count_at(&small);
    let mut pos = count_at + 4;
    for _ in 0..3 {
        pos += 4 + u32::from_le_bytes(b[pos..pos + 4].try_into().unwrap()) as usize;
    }
    for field in [pos + 8, pos + 16] {
        let v = i64::from_le_bytes(b[field..field + 8].try_into().unwrap()) - delta;
        b[field..field + 8].copy_from_slice(&v.to_le_bytes());
    }
    let g = read("spliced", &b, "density");
    assert_eq!((g.scale, g.translation), ([1.0; 3], t));
    assert_eq!((g.tiles, g.leaves), (uniform.tiles, uniform.leaves));

    let rotated = fixture("rotated.vdb");
    let at = rotated
        .windows(13)
        .position(|w| w == b"\x09\0\0\0AffineMap")
        .expect("map")
        + 13;
    let mut b = rotated.clone();
    let m: [f64; 16] = [
        0.5, 0., 0., 0., 0., 0.25, 0., 0., 0., 0., 2., 0., 1., 2., 3., 1.,
    ];
    for (i, v) in m.iter().enumerate() {
        b[at + 8 * i..at + 8 * i + 8].copy_from_slice(&v.to_le_bytes());
    }
    let g = read("spliced", &b, "density");
    assert_eq!(
        (g.scale, g.translation),
        ([0.5, 0.25, 2.0], [1.0, 2.0, 3.0])
    );
    assert_eq!(g.leaves.len(), 7);
}

/// Where OpenVDB's file header ends and its grid count lies (header 57 bytes, then the file's
/// metadata).
fn openvdb_grid_count_at(bytes: &[u8]) -> usize {
    let mut pos = 8 + 4 + 8 + 1 + 36;
    let u32_at = |p: usize| u32::from_le_bytes(bytes[p..p + 4].try_into().unwrap()) as usize;
    let n = u32_at(pos);
    pos += 4;
    for _ in 0..n {
        pos += 4 + u32_at(pos);
        pos += 4 + u32_at(pos);
        pos += 4 + u32_at(pos);
    }
    pos
}

#[test]
fn hostile_counts_and_offsets_give_errors_without_allocating() {
    let two = fixture("two_floats.vdb");
    let count_at = openvdb_grid_count_at(&two);
    assert_eq!(&two[count_at..count_at + 4], &2i32.to_le_bytes());
    for (at, value) in [
        (count_at, i32::MAX.to_le_bytes()),
        (count_at, (-1i32).to_le_bytes()),
        // The file's metadata count.
        (57, u32::MAX.to_le_bytes()),
        // The first descriptor's name length.
        (count_at + 4, u32::MAX.to_le_bytes()),
    ] {
        let mut b = two.clone();
        b[at..at + 4].copy_from_slice(&value);
        let (r, peak) = peak_of(|| __vdb_read_for_tests(&b, Some("a")));
        assert!(r.is_err(), "{at}");
        assert!(peak < 4 * b.len(), "{at}: {peak} bytes");
    }

    // NanoVDB: a grid size far past what its bytes can hold, and node counts past the grid.
    let small = fixture("small.nvdb");
    let mut b = small.clone();
    b[16..24].copy_from_slice(&(1u64 << 40).to_le_bytes());
    let (r, peak) = peak_of(|| __vdb_read_for_tests(&b, None));
    assert!(r.is_err());
    assert!(peak < 4 * b.len(), "{peak} bytes");
    let grid = 16 + 176 + 8; // the segment header, the file metadata and the name "density\0"
    let tree = grid + 672;
    for level in 0..3 {
        let mut b = small.clone();
        let at = tree + 32 + 4 * level;
        b[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        let (r, peak) = peak_of(|| __vdb_read_for_tests(&b, None));
        assert!(matches!(r, Err(VdbError::Corrupt { .. })), "{level}: {r:?}");
        assert!(peak < 4 * b.len(), "{level}: {peak} bytes");
    }
    // Two slots of a lower node pointing at the same leaf: refused (else a file could make
    // one leaf appear 4096 times per lower node).
    let lower = tree + u64::from_le_bytes(small[tree + 8..tree + 16].try_into().unwrap()) as usize;
    let children: Vec<usize> = (0..4096)
        .filter(|n| small[lower + 544 + n / 8] >> (n % 8) & 1 == 1)
        .collect();
    assert!(children.len() >= 2);
    let mut b = small.clone();
    let (s0, s1) = (
        lower + 1088 + 8 * children[0],
        lower + 1088 + 8 * children[1],
    );
    let word: [u8; 8] = b[s0..s0 + 8].try_into().unwrap();
    b[s1..s1 + 8].copy_from_slice(&word);
    match __vdb_read_for_tests(&b, None) {
        Err(VdbError::Corrupt { what, .. }) => {
            assert!(what.contains("child of two nodes"), "{what}")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn every_truncation_is_an_error_but_at_a_nanovdb_segment_end() {
    // An OpenVDB file's last grid ends at the file's end; a NanoVDB file is a sequence of
    // segments (nanovdb_convert writes one per grid), so a cut between two is a valid file
    // with fewer grids.
    for (file, name, segments) in [
        ("two_floats.vdb", "b", 0),
        ("small_half_none.vdb", "density", 0),
        ("transforms_zip.nvdb", "scale", 3),
    ] {
        let bytes = fixture(file);
        let full = __vdb_read_for_tests(&bytes, Some(name)).unwrap();
        let start = Instant::now();
        let mut oks = 0;
        for len in 0..bytes.len() {
            if let Ok(g) = __vdb_read_for_tests(&bytes[..len], Some(name)) {
                assert_eq!(g, full, "{file} cut at {len}");
                oks += 1;
            }
        }
        assert_eq!(oks, segments, "{file}");
        assert!(start.elapsed() < Duration::from_secs(60));
    }
    // Vec3 grids: half floats with ZIP, and a NanoVDB file (nanovdb_convert wrote one
    // segment per grid: the cut after the first keeps "albedo").
    for (file, name, segments) in [
        ("rgb_half_zip.vdb", "density", 0),
        ("rgb_zip.nvdb", "albedo", 1),
    ] {
        let bytes = fixture(file);
        let full = __vdb_read_vec3_for_tests(&bytes, Some(name)).unwrap();
        let mut oks = 0;
        for len in 0..bytes.len() {
            let (r, peak) = peak_of(|| __vdb_read_vec3_for_tests(&bytes[..len], Some(name)));
            assert!(
                peak <= 64 * bytes.len() + (4 << 20),
                "{file} cut at {len}: {peak}"
            );
            if let Ok(g) = r {
                assert_eq!(g, full, "{file} cut at {len}");
                oks += 1;
            }
        }
        assert_eq!(oks, segments, "{file}");
    }
}

#[test]
fn mutated_files_give_errors_or_grids_never_panics() {
    // Fixed seed; each mutation sets 1 to 4 bytes at random places to random values, or
    // overwrites 4 or 8 bytes with an extreme count. Every read must end (no loop in the
    // readers runs longer than the bytes left), never panic, and allocate at most 64 times
    // the file's size plus 4 MiB (the readers' bounds are 96 times for OpenVDB's tiles and
    // 1032 times for a compressed NanoVDB grid; these files' decoded grids are under 4 MiB).
    let mut rng = Pcg64::seed_from_u64(0x5eed_0013);
    let mut outcomes = [0usize; 2];
    // (file, grid, mutations, whether it is a Vec3 grid).
    for (file, name, mutations, vec3) in [
        ("two_floats.vdb", "a", 2000, false),
        ("small_half_none.vdb", "density", 500, false),
        ("small.nvdb", "density", 1000, false),
        ("transforms_zip.nvdb", "uniform", 1000, false),
        ("cloud_blosc.nvdb", "temperature", 500, false),
        ("cloud_blosc.vdb", "temperature", 500, false),
        ("cloud_zip.vdb", "density", 500, false),
        ("rgb_blosc.vdb", "density", 500, true),
        ("rgb_half_zip.vdb", "density", 500, true),
        ("rgb_blosc.nvdb", "density", 300, true),
        ("rgb_zip.nvdb", "albedo", 300, true),
    ] {
        let original = fixture(file);
        for _ in 0..mutations {
            let mut b = original.clone();
            // Half the mutations hit the first 2 KiB (headers, descriptors, NanoVDB's grid,
            // tree and root data), the rest anywhere.
            let span = if rng.random_bool(0.5) {
                b.len().min(2048)
            } else {
                b.len()
            };
            if rng.random_bool(0.8) {
                for _ in 0..rng.random_range(1..=4) {
                    let at = rng.random_range(0..span);
                    b[at] = rng.random();
                }
            } else {
                let width = if rng.random_bool(0.5) { 4 } else { 8 };
                let at = rng.random_range(0..span - width);
                let v: [u8; 8] = match rng.random_range(0..3) {
                    0 => [0xff; 8],
                    1 => [0xff, 0xff, 0xff, 0x7f, 0, 0, 0, 0],
                    _ => (u64::MAX - rng.random_range(0..1000u64)).to_le_bytes(),
                };
                b[at..at + width].copy_from_slice(&v[..width]);
            }
            let (ok, peak) = peak_of(|| {
                if vec3 {
                    __vdb_read_vec3_for_tests(&b, Some(name)).is_ok()
                } else {
                    __vdb_read_for_tests(&b, Some(name)).is_ok()
                }
            });
            outcomes[ok as usize] += 1;
            assert!(peak <= 64 * b.len() + (4 << 20), "{file}: {peak} bytes");
        }
    }
    // Both outcomes occur (mutated values read; mutated structure refused).
    assert!(outcomes[0] > 100 && outcomes[1] > 100, "{outcomes:?}");
}

// ---- Vec3 grids (tests/data/vdb/rgb_*, expected_vec3.txt). ----

#[derive(Default)]
struct ExpectedVec3 {
    background: [u32; 3],
    leaves: usize,
    tiles_count: usize,
    scale: [f64; 3],
    translation: [f64; 3],
    tiles: Vec<([i32; 3], u32, [u32; 3], bool)>,
    leaf_hashes: Vec<([i32; 3], u64)>,
    voxels: Vec<([i32; 3], [u32; 3])>,
    trilinear: Vec<([f64; 3], [f64; 3])>,
}

/// expected_vec3.txt by (file, grid).
fn expected_vec3() -> BTreeMap<(String, String), ExpectedVec3> {
    let text = String::from_utf8(fixture("expected_vec3.txt")).unwrap();
    let mut out: BTreeMap<(String, String), ExpectedVec3> = BTreeMap::new();
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<&str> = line.split_whitespace().collect();
        let e = out.entry((f[1].to_string(), f[2].to_string())).or_default();
        let int = |s: &str| s.parse::<i32>().unwrap();
        let three = |s: &str| -> [String; 3] {
            let v: Vec<&str> = s.split(',').collect();
            assert_eq!(v.len(), 3, "{s}");
            [0, 1, 2].map(|c| v[c].to_string())
        };
        let hex3 = |s: &str| three(s).map(|x| u32::from_str_radix(&x, 16).unwrap());
        let f64s = |s: &str| three(s).map(|x| x.parse::<f64>().unwrap());
        match f[0] {
            "grid" => {
                for kv in &f[3..] {
                    let (k, v) = kv.split_once('=').unwrap();
                    match k {
                        "type" => assert_eq!(v, "vec3s"),
                        "background" => e.background = hex3(v),
                        "leaves" => e.leaves = v.parse().unwrap(),
                        "tiles" => e.tiles_count = v.parse().unwrap(),
                        "scale" => e.scale = f64s(v),
                        "translation" => e.translation = f64s(v),
                        _ => {}
                    }
                }
            }
            "tile" => e.tiles.push((
                [int(f[3]), int(f[4]), int(f[5])],
                f[6].parse().unwrap(),
                hex3(f[7]),
                f[8] == "1",
            )),
            "leaf" => e.leaf_hashes.push((
                [int(f[3]), int(f[4]), int(f[5])],
                u64::from_str_radix(f[6], 16).unwrap(),
            )),
            "voxel" => e
                .voxels
                .push(([int(f[3]), int(f[4]), int(f[5])], hex3(f[6]))),
            "trilinear" => e.trilinear.push((
                [
                    f[3].parse().unwrap(),
                    f[4].parse().unwrap(),
                    f[5].parse().unwrap(),
                ],
                f64s(f[6]),
            )),
            other => panic!("unknown line {other}"),
        }
    }
    out
}

/// Check Vec3 grid `g`, read from `file`, against OpenVDB's expectations `e`, component by
/// component.
fn check_vec3(file: &str, g: &VdbReadForTests<[f32; 3]>, e: &ExpectedVec3) {
    let at = format!("{file} {}", g.name);
    let bits = |v: [f32; 3]| v.map(f32::to_bits);
    assert_eq!(bits(g.background), e.background, "{at}: background");
    assert_eq!(g.scale, e.scale, "{at}: scale");
    assert_eq!(g.translation, e.translation, "{at}: translation");
    let tiles: Vec<_> = g
        .tiles
        .iter()
        .map(|&(o, l, v, a)| (o, l, bits(v), a))
        .collect();
    assert_eq!(tiles.len(), e.tiles_count, "{at}: tile count");
    assert_eq!(tiles, e.tiles, "{at}: tiles");
    assert_eq!(g.leaves.len(), e.leaves, "{at}: leaf count");
    let hashes: Vec<_> = g
        .leaves
        .iter()
        .map(|(o, v)| (*o, fnv1a(&v.iter().flatten().copied().collect::<Vec<_>>())))
        .collect();
    assert_eq!(hashes, e.leaf_hashes, "{at}: leaves");
    assert!(e.voxels.len() > 50);
    for &(ijk, want) in &e.voxels {
        assert_eq!(bits(g.value(ijk)), want, "{at}: voxel {ijk:?}");
    }
    assert_eq!(e.trilinear.len(), 60);
    for &(p, want) in &e.trilinear {
        let b = p.map(|c| c.floor());
        let f = [0, 1, 2].map(|a| p[a] - b[a]);
        let mut v = [0.0; 3];
        for corner in 0..8 {
            let d = [corner >> 2 & 1, corner >> 1 & 1, corner & 1];
            let w: f64 = (0..3)
                .map(|a| if d[a] == 1 { f[a] } else { 1.0 - f[a] })
                .product();
            let x = g.value([0, 1, 2].map(|a| b[a] as i32 + d[a]));
            for c in 0..3 {
                v[c] += w * x[c] as f64;
            }
        }
        for c in 0..3 {
            assert!(
                (v[c] - want[c]).abs() <= 1e-12 * want[c].abs().max(1.0),
                "{at}: trilinear {p:?} component {c}: {} vs {}",
                v[c],
                want[c]
            );
        }
    }
}

fn read_vec3(file: &str, bytes: &[u8], name: &str) -> VdbReadForTests<[f32; 3]> {
    __vdb_read_vec3_for_tests(bytes, Some(name)).unwrap_or_else(|e| panic!("{file} {name}: {e}"))
}

/// Vec3 files holding the same grids as the expectations' file.
const VARIANTS_VEC3: [(&str, &str); 6] = [
    ("rgb_zip.vdb", "rgb_blosc.vdb"),
    ("rgb_none.vdb", "rgb_blosc.vdb"),
    ("rgb_blosc_nomask.vdb", "rgb_blosc.vdb"),
    ("rgb_half_zip.vdb", "rgb_half.vdb"),
    ("rgb_zip.nvdb", "rgb_blosc.vdb"),
    ("rgb_blosc.nvdb", "rgb_blosc.vdb"),
];

#[test]
fn every_vec3_fixture_reads_what_openvdb_reads() {
    let expected = expected_vec3();
    assert_eq!(expected.len(), 5);
    let mut checked = 0;
    for ((file, grid), e) in &expected {
        let files = std::iter::once(file.as_str())
            .chain(VARIANTS_VEC3.iter().filter(|v| v.1 == file).map(|v| v.0));
        for f in files {
            let bytes = fixture(f);
            check_vec3(f, &read_vec3(f, &bytes, grid), e);
            checked += 1;
        }
    }
    // rgb_blosc.vdb's two grids in it and its five variants, rgb_half.vdb's one in two
    // files, two_vec3.vdb's two.
    assert_eq!(checked, 2 * 6 + 2 + 2);
    // The cloud's three components are three different fields, and half floats round.
    let e = &expected[&("rgb_blosc.vdb".to_string(), "density".to_string())];
    let distinct = |c: usize, d: usize| e.voxels.iter().filter(|v| v.1[c] != v.1[d]).count();
    assert!(distinct(0, 1) > 25 && distinct(1, 2) > 25 && distinct(0, 2) > 25);
    let h = &expected[&("rgb_half.vdb".to_string(), "density".to_string())];
    assert_ne!(e.leaf_hashes, h.leaf_hashes);
}

#[test]
fn vec3_openvdb_and_nanovdb_give_the_same_grids() {
    for (nano, open) in VARIANTS_VEC3.iter().filter(|v| v.0.ends_with(".nvdb")) {
        let (nb, ob) = (fixture(nano), fixture(open));
        let names = __vdb_grid_names_for_tests(&nb).unwrap();
        assert_eq!(names.len(), 2, "{names:?}");
        for (name, ty) in names {
            assert_eq!(ty, "Vec3f");
            let (n, o) = (read_vec3(nano, &nb, &name), read_vec3(open, &ob, &name));
            let bits = |g: &VdbReadForTests<[f32; 3]>| {
                (
                    g.background.map(f32::to_bits),
                    g.tiles
                        .iter()
                        .map(|t| (t.0, t.1, t.2.map(f32::to_bits), t.3))
                        .collect::<Vec<_>>(),
                    g.leaves
                        .iter()
                        .map(|l| {
                            (
                                l.0,
                                l.1.iter().map(|v| v.map(f32::to_bits)).collect::<Vec<_>>(),
                            )
                        })
                        .collect::<Vec<_>>(),
                )
            };
            assert_eq!(bits(&n), bits(&o), "{nano} vs {open}: {name}");
            assert_eq!(n, o, "{nano} vs {open}: {name}");
        }
    }
}

#[test]
fn vec3_grids_are_chosen_by_name_density_or_the_only_vec3_grid() {
    let rgb = fixture("rgb_blosc.vdb");
    let names = __vdb_grid_names_for_tests(&rgb).unwrap();
    assert!(names.iter().all(|n| n.1 == "Tree_vec3s_5_4_3"), "{names:?}");
    assert_eq!(
        __vdb_read_vec3_for_tests(&rgb, None).unwrap().name,
        "density"
    );
    assert_eq!(read_vec3("rgb_blosc.vdb", &rgb, "albedo").name, "albedo");
    // A half-float Vec3 grid's type, as the float grids', without the suffix.
    let half = __vdb_grid_names_for_tests(&fixture("rgb_half.vdb")).unwrap();
    assert_eq!(half[0].1, "Tree_vec3s_5_4_3");
    let nano = fixture("rgb_blosc.nvdb");
    assert_eq!(
        __vdb_read_vec3_for_tests(&nano, None).unwrap().name,
        "density"
    );

    // The float reader refuses a Vec3 grid, naming the medium that reads it.
    match __vdb_read_for_tests(&rgb, None) {
        Err(e @ VdbError::NoFloatGrid { .. }) => {
            assert!(e.to_string().contains("ChromaticVdbGrid"), "{e}")
        }
        other => panic!("{other:?}"),
    }
    for bytes in [&rgb, &nano] {
        let f = feature(__vdb_read_for_tests(bytes, Some("density")));
        assert!(
            f.contains("Vec3 grid") && f.contains("ChromaticVdbGrid"),
            "{f}"
        );
    }
    // And the Vec3 reader a float grid.
    let two = fixture("two_floats.vdb");
    match __vdb_read_vec3_for_tests(&two, None) {
        Err(VdbError::NoVec3Grid { available }) => assert_eq!(available.len(), 2),
        other => panic!("{other:?}"),
    }
    let f = match __vdb_read_vec3_for_tests(&two, Some("a")) {
        Err(VdbError::Unsupported { feature }) => feature,
        other => panic!("{other:?}"),
    };
    assert!(f.contains("float grid") && f.contains("VdbGrid"), "{f}");
    match __vdb_read_vec3_for_tests(&fixture("two_vec3.vdb"), None) {
        Err(VdbError::AmbiguousVec3Grid { mut vec3_grids }) => {
            vec3_grids.sort();
            assert_eq!(vec3_grids, ["a", "b"]);
        }
        other => panic!("{other:?}"),
    }
    // Files of a float grid and a Vec3 grid: each reader takes its own.
    for file in ["mixed.vdb", "mixed_zip.nvdb"] {
        let mixed = fixture(file);
        let v = __vdb_read_vec3_for_tests(&mixed, None).unwrap();
        assert_eq!(v.name, "velocity");
        assert_eq!(v.value([1, 2, 3]), [1.0, 2.0, 3.0], "{file}");
        assert_eq!(v.value([4, 0, 0]), [0.0; 3], "{file}");
        assert_eq!(__vdb_read_for_tests(&mixed, None).unwrap().name, "smoke");
    }
    let vec3 = fixture("vec3.vdb");
    assert_eq!(
        __vdb_read_vec3_for_tests(&vec3, None).unwrap().name,
        "velocity"
    );
    match __vdb_read_vec3_for_tests(&vec3, Some("mask")) {
        Err(VdbError::Unsupported { feature }) => assert!(feature.contains("bool grid")),
        other => panic!("{other:?}"),
    }
}
