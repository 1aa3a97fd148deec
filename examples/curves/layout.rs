//! The layout of the example's EXR files, written and read back in one place so that the
//! tests check the very code that writes them.
//!
//! Every file is one scan-line layer of `f32` channels, ZIP-compressed (lossless), with the
//! rows stored top to bottom. A [`Table`] is `width` columns by `height` rows of named
//! channels, each row-major (`data[row * width + column]`), plus named attributes. The
//! channels are stored in the alphabetical order the format requires; names say what they
//! hold, so their order carries no meaning. The attributes are stored as custom header
//! attributes, which `exrheader` and every EXR reader list.

use exr::prelude::traits::*;
use exr::prelude::{
    AnyChannel, AnyChannels, AttributeValue, Encoding, FlatSamples, Image, Layer, LayerAttributes,
    SmallVec, Text,
};
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// The value of one header attribute.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// An ASCII text.
    Text(String),
    /// A list of ASCII texts.
    TextList(Vec<String>),
    /// A 32-bit integer.
    I32(i32),
    /// A 32-bit float.
    F32(f32),
    /// A 64-bit float.
    F64(f64),
}

/// A grid of named `f32` channels and its attributes: what one EXR file holds.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// The layer's name (`curves` or `image`), which says how to read the rows.
    pub layer: String,
    /// Columns: distance samples along the segment, or pixels across an image.
    pub width: usize,
    /// Rows: walks, running averages, or pixel rows.
    pub height: usize,
    /// The channels, each `width * height` values, row-major.
    pub channels: BTreeMap<String, Vec<f32>>,
    /// The attributes, by name.
    pub attributes: BTreeMap<String, Value>,
}

/// Why a table could not be written or read.
#[derive(Debug)]
pub enum LayoutError {
    /// A channel's length is not `width * height`, or the table is empty.
    Shape(String),
    /// A name or a text is not ASCII (the format stores Latin-1 bytes; ASCII is portable).
    NotAscii(String),
    /// The file holds something this layout does not describe.
    Unexpected(String),
    /// The EXR library failed, for this path.
    Exr(PathBuf, exr::error::Error),
}

impl fmt::Display for LayoutError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LayoutError::Shape(why) => write!(f, "malformed table: {why}"),
            LayoutError::NotAscii(text) => write!(f, "EXR text must be ASCII: {text:?}"),
            LayoutError::Unexpected(why) => write!(f, "unexpected EXR content: {why}"),
            LayoutError::Exr(path, e) => write!(f, "{}: {e}", path.display()),
        }
    }
}

impl std::error::Error for LayoutError {}

fn text(s: &str) -> Result<Text, LayoutError> {
    if !s.is_ascii() {
        return Err(LayoutError::NotAscii(s.to_string()));
    }
    Text::new_or_none(s).ok_or_else(|| LayoutError::NotAscii(s.to_string()))
}

impl Table {
    /// An empty table of `width` by `height` with no channel and no attribute.
    pub fn new(layer: &str, width: usize, height: usize) -> Table {
        Table {
            layer: layer.to_string(),
            width,
            height,
            channels: BTreeMap::new(),
            attributes: BTreeMap::new(),
        }
    }

    /// The channel `name`, if present.
    pub fn channel(&self, name: &str) -> Option<&[f32]> {
        self.channels.get(name).map(Vec::as_slice)
    }

    /// Row `row` of channel `name`.
    pub fn row(&self, name: &str, row: usize) -> Option<&[f32]> {
        let w = self.width;
        self.channel(name)
            .filter(|_| row < self.height)
            .map(|c| &c[row * w..(row + 1) * w])
    }

    /// Set an attribute.
    pub fn set(&mut self, name: &str, value: Value) {
        self.attributes.insert(name.to_string(), value);
    }

    /// The text attribute `name`.
    pub fn text(&self, name: &str) -> Option<&str> {
        match self.attributes.get(name) {
            Some(Value::Text(t)) => Some(t),
            _ => None,
        }
    }

    /// The integer attribute `name`.
    pub fn int(&self, name: &str) -> Option<i32> {
        match self.attributes.get(name) {
            Some(Value::I32(v)) => Some(*v),
            _ => None,
        }
    }

    /// The float attribute `name` (stored as `f32` or `f64`).
    pub fn float(&self, name: &str) -> Option<f64> {
        match self.attributes.get(name) {
            Some(Value::F32(v)) => Some(*v as f64),
            Some(Value::F64(v)) => Some(*v),
            _ => None,
        }
    }

    /// Write the table to `path` as one ZIP-compressed scan-line layer.
    pub fn write(&self, path: &Path) -> Result<(), LayoutError> {
        let n = self.width * self.height;
        if n == 0 {
            return Err(LayoutError::Shape(format!(
                "{} x {} has no pixel",
                self.width, self.height
            )));
        }
        if self.channels.is_empty() {
            return Err(LayoutError::Shape("no channel".into()));
        }
        let mut list = Vec::with_capacity(self.channels.len());
        for (name, data) in &self.channels {
            if data.len() != n {
                return Err(LayoutError::Shape(format!(
                    "channel {name} has {} values, needs {n}",
                    data.len()
                )));
            }
            list.push(AnyChannel::new(text(name)?, FlatSamples::F32(data.clone())));
        }
        let mut attributes = LayerAttributes::named(text(&self.layer)?);
        for (name, value) in &self.attributes {
            let value = match value {
                Value::Text(t) => AttributeValue::Text(text(t)?),
                Value::TextList(ts) => AttributeValue::TextVector(
                    ts.iter().map(|t| text(t)).collect::<Result<_, _>>()?,
                ),
                Value::I32(v) => AttributeValue::I32(*v),
                Value::F32(v) => AttributeValue::F32(*v),
                Value::F64(v) => AttributeValue::F64(*v),
            };
            attributes.other.insert(text(name)?, value);
        }
        let layer = Layer::new(
            (self.width, self.height),
            attributes,
            Encoding::SMALL_LOSSLESS,
            AnyChannels::sort(SmallVec::from_vec(list)),
        );
        Image::from_layer(layer)
            .write()
            .to_file(path)
            .map_err(|e| LayoutError::Exr(path.to_path_buf(), e))
    }

    /// Read a table written by [`write`](Self::write) (or any single-layer EXR of flat
    /// channels, converted to `f32`).
    pub fn read(path: &Path) -> Result<Table, LayoutError> {
        let image = read()
            .no_deep_data()
            .largest_resolution_level()
            .all_channels()
            .first_valid_layer()
            .all_attributes()
            .from_file(path)
            .map_err(|e| LayoutError::Exr(path.to_path_buf(), e))?;
        let layer = image.layer_data;
        let size = layer.size;
        let mut table = Table::new(
            &layer
                .attributes
                .layer_name
                .as_ref()
                .map(Text::to_string)
                .unwrap_or_default(),
            size.width(),
            size.height(),
        );
        for channel in layer.channel_data.list {
            let data = match channel.sample_data {
                FlatSamples::F32(v) => v,
                other => other.values_as_f32().collect(),
            };
            table.channels.insert(channel.name.to_string(), data);
        }
        for (name, value) in layer.attributes.other {
            let value = match value {
                AttributeValue::Text(t) => Value::Text(t.to_string()),
                AttributeValue::TextVector(ts) => {
                    Value::TextList(ts.iter().map(Text::to_string).collect())
                }
                AttributeValue::I32(v) => Value::I32(v),
                AttributeValue::F32(v) => Value::F32(v),
                AttributeValue::F64(v) => Value::F64(v),
                other => {
                    return Err(LayoutError::Unexpected(format!(
                        "attribute {name} has an unsupported type: {other:?}"
                    )));
                }
            };
            table.attributes.insert(name.to_string(), value);
        }
        Ok(table)
    }
}
