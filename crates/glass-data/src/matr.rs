//! The 2D3D-MATR preprocessed benchmark layout (reader and writer).
//!
//! ```text
//! <root>/metadata/{train,val,test}.pkl        list of dicts, one per image-fragment pair
//! <root>/metadata/{split}-full.pkl            the 7-Scenes names of the same (either is read)
//! <root>/data/<scene>/camera-intrinsics.txt   3x3 K
//! <root>/data/<relative paths of the pkl>     colour image, u16 mm depth PNG, (N, 3) .npy cloud
//! ```
//!
//! Each dict has the keys of [`METADATA_KEYS`]: `scene_name` (str), `image_file`,
//! `depth_file`, `cloud_file` (str, relative to `data/`), `overlap` (float) and
//! `cloud_to_image` (4x4 float array: fragment frame -> camera frame of the image,
//! `x_cam = R p + t`). Further keys are allowed and ignored.

use std::path::{Path, PathBuf};

use glass_geometry::{DepthDecoding, DepthMap, Intrinsics, Se3};
use image::RgbImage;
use nalgebra::Matrix4;

use crate::error::{DataError, Result};
use crate::formats::npy::read_npy_points;
use crate::formats::pickle::{self, NdArray, Value};
use crate::io::{read_depth_png, read_rgb};

/// The keys every metadata entry must have, in the order the writer emits them.
pub const METADATA_KEYS: [&str; 6] = [
    "scene_name",
    "image_file",
    "depth_file",
    "cloud_file",
    "overlap",
    "cloud_to_image",
];

/// The splits of the benchmark, in file order.
pub const SPLITS: [&str; 3] = ["train", "val", "test"];

/// One image-fragment pair of the metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct MatrPair {
    pub scene_name: String,
    /// Colour image, relative to `data/`.
    pub image_file: String,
    /// 16-bit depth PNG of the image (mm), relative to `data/`.
    pub depth_file: String,
    /// `(N, 3)` float fragment cloud in metres, relative to `data/`.
    pub cloud_file: String,
    /// Overlap ratio of the pair, in [0, 1].
    pub overlap: f64,
    /// Fragment frame -> camera frame of the image.
    pub cloud_to_image: Se3,
}

/// One pair loaded from disk.
#[derive(Debug, Clone)]
pub struct MatrSample {
    pub pair: MatrPair,
    pub image: RgbImage,
    pub depth: DepthMap,
    /// `(N, 3)` fragment points, m, fragment frame.
    pub cloud: Vec<[f32; 3]>,
    pub intrinsics: Intrinsics,
}

/// Reads a metadata pickle. Errors name the file, and for a malformed entry its index and the
/// key at fault.
pub fn read_metadata(path: impl AsRef<Path>) -> Result<Vec<MatrPair>> {
    let path = path.as_ref();
    let value = pickle::read_file(path)?;
    pairs_from_value(&value).map_err(|error| match error {
        MetadataError::NotAList(reason) => DataError::Format {
            path: path.to_owned(),
            reason,
        },
        MetadataError::Entry { index, reason } => DataError::MetadataEntry {
            path: path.to_owned(),
            index,
            reason,
        },
    })
}

/// Why a decoded pickle is not 2D3D-MATR metadata.
#[derive(Debug, Clone, PartialEq)]
pub enum MetadataError {
    /// The value is not a list (the reason names what it is).
    NotAList(String),
    /// Entry `index` is malformed (the reason names the key at fault).
    Entry { index: usize, reason: String },
}

/// Decodes metadata pickle bytes into its pairs (the in-memory half of [`read_metadata`]);
/// a pickle error is `NotAList` with its byte offset in the reason.
pub fn parse_metadata(bytes: &[u8]) -> std::result::Result<Vec<MatrPair>, MetadataError> {
    let value = pickle::from_bytes(bytes).map_err(|(offset, reason)| {
        MetadataError::NotAList(format!("pickle error at byte {offset}: {reason}"))
    })?;
    pairs_from_value(&value)
}

/// Interprets a decoded metadata pickle: a list of dicts with the [`METADATA_KEYS`].
pub fn pairs_from_value(value: &Value) -> std::result::Result<Vec<MatrPair>, MetadataError> {
    let Value::List(entries) = value else {
        return Err(MetadataError::NotAList(format!(
            "expected a list of dicts (2D3D-MATR metadata), found {}",
            value.type_name()
        )));
    };
    entries
        .iter()
        .enumerate()
        .map(|(index, entry)| {
            parse_entry(entry).map_err(|reason| MetadataError::Entry { index, reason })
        })
        .collect()
}

fn parse_entry(entry: &Value) -> std::result::Result<MatrPair, String> {
    if !matches!(entry, Value::Dict(_)) {
        return Err(format!("expected a dict, found {}", entry.type_name()));
    }
    let field = |key: &str| entry.get(key).ok_or_else(|| format!("missing key '{key}'"));
    let text = |key: &str| match field(key)? {
        Value::Str(s) => Ok(s.clone()),
        other => Err(format!(
            "key '{key}' is {}, expected str",
            other.type_name()
        )),
    };
    let overlap = field("overlap")?
        .as_f64()
        .filter(|x| x.is_finite())
        .ok_or_else(|| "key 'overlap' is not a finite number".to_owned())?;
    Ok(MatrPair {
        scene_name: text("scene_name")?,
        image_file: text("image_file")?,
        depth_file: text("depth_file")?,
        cloud_file: text("cloud_file")?,
        overlap,
        cloud_to_image: parse_transform(field("cloud_to_image")?)?,
    })
}

fn parse_transform(value: &Value) -> std::result::Result<Se3, String> {
    let Value::Array(NdArray { shape, data, .. }) = value else {
        return Err(format!(
            "key 'cloud_to_image' is {}, expected a 4x4 numpy array",
            value.type_name()
        ));
    };
    if shape.as_slice() != [4, 4] {
        return Err(format!(
            "key 'cloud_to_image' has shape {shape:?}, expected (4, 4)"
        ));
    }
    Se3::from_matrix_orthonormalised(&Matrix4::from_row_slice(data))
        .map_err(|e| format!("key 'cloud_to_image': {e}"))
}

/// The metadata of `pairs` as the Python value 2D3D-MATR loads: a list of dicts.
pub fn metadata_value(pairs: &[MatrPair]) -> Value {
    Value::List(pairs.iter().map(entry_value).collect())
}

fn entry_value(pair: &MatrPair) -> Value {
    let s = |x: &str| Value::Str(x.to_owned());
    let m = pair.cloud_to_image.matrix();
    let data: Vec<f64> = (0..4)
        .flat_map(|r| (0..4).map(move |c| m[(r, c)]))
        .collect();
    Value::Dict(vec![
        (s("scene_name"), s(&pair.scene_name)),
        (s("image_file"), s(&pair.image_file)),
        (s("depth_file"), s(&pair.depth_file)),
        (s("cloud_file"), s(&pair.cloud_file)),
        (s("overlap"), Value::Float(pair.overlap)),
        (
            s("cloud_to_image"),
            Value::Array(NdArray {
                shape: vec![4, 4],
                dtype: "<f8".into(),
                data,
            }),
        ),
    ])
}

/// Writes a metadata pickle atomically.
pub fn write_metadata(path: impl AsRef<Path>, pairs: &[MatrPair]) -> Result<()> {
    pickle::write_file(path, &metadata_value(pairs))
}

/// A 2D3D-MATR benchmark folder.
#[derive(Debug, Clone)]
pub struct MatrBenchmark {
    pub root: PathBuf,
    pub decoding: DepthDecoding,
}

impl MatrBenchmark {
    /// Opens a benchmark folder: it must hold `metadata/` and `data/`.
    pub fn open(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref().to_owned();
        for sub in ["metadata", "data"] {
            if !root.join(sub).is_dir() {
                return Err(DataError::Format {
                    path: root.clone(),
                    reason: format!("not a 2D3D-MATR benchmark folder: no '{sub}/' inside"),
                });
            }
        }
        Ok(Self {
            root,
            decoding: DepthDecoding::default(),
        })
    }

    /// The metadata file of a split: `{split}.pkl`, else the 7-Scenes name `{split}-full.pkl`.
    pub fn metadata_path(&self, split: &str) -> Result<PathBuf> {
        let dir = self.root.join("metadata");
        [format!("{split}.pkl"), format!("{split}-full.pkl")]
            .iter()
            .map(|name| dir.join(name))
            .find(|p| p.is_file())
            .ok_or_else(|| DataError::Format {
                path: dir.join(format!("{split}.pkl")),
                reason: format!(
                    "no metadata for split '{split}' ({split}.pkl or {split}-full.pkl)"
                ),
            })
    }

    /// Reads the pairs of a split.
    pub fn read_split(&self, split: &str) -> Result<Vec<MatrPair>> {
        read_metadata(self.metadata_path(split)?)
    }

    /// The intrinsics of a scene: `data/<scene>/camera-intrinsics.txt`.
    pub fn intrinsics(&self, scene_name: &str) -> Result<Intrinsics> {
        Ok(Intrinsics::read(
            self.root
                .join("data")
                .join(scene_name)
                .join("camera-intrinsics.txt"),
        )?)
    }

    /// A path of the metadata, resolved against `data/`.
    pub fn data_path(&self, relative: &str) -> PathBuf {
        self.root.join("data").join(relative)
    }

    /// Loads the image, depth, cloud and intrinsics of a pair; image and depth must have the
    /// same size.
    pub fn load(&self, pair: &MatrPair) -> Result<MatrSample> {
        let image_path = self.data_path(&pair.image_file);
        let image = read_rgb(&image_path)?;
        let size = (image.width() as usize, image.height() as usize);
        let depth = read_depth_png(self.data_path(&pair.depth_file), self.decoding, Some(size))?;
        Ok(MatrSample {
            pair: pair.clone(),
            image,
            depth,
            cloud: read_npy_points(self.data_path(&pair.cloud_file))?,
            intrinsics: self.intrinsics(&pair.scene_name)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn pair(i: u32) -> MatrPair {
        MatrPair {
            scene_name: "redkitchen".into(),
            image_file: format!("redkitchen/seq-01/color_{i:03}.png"),
            depth_file: format!("redkitchen/seq-01/depth_{i:03}.png"),
            cloud_file: "redkitchen/seq-01/cloud_000.npy".into(),
            overlap: 0.5 + f64::from(i) * 0.01,
            cloud_to_image: Se3::from_axis_angle(
                Vector3::new(0.1, -0.2, 0.05 * f64::from(i)),
                Vector3::new(0.3, 0.0, -1.5),
            ),
        }
    }

    #[test]
    fn metadata_round_trips_through_the_pickle_writer() {
        let pairs: Vec<MatrPair> = (0..3).map(pair).collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("test.pkl");
        write_metadata(&path, &pairs).unwrap();
        let back = read_metadata(&path).unwrap();
        assert_eq!(back.len(), 3);
        for (a, b) in pairs.iter().zip(&back) {
            assert_eq!(a.image_file, b.image_file);
            assert_eq!(a.overlap, b.overlap);
            assert!(a.cloud_to_image.rotation_error_deg(&b.cloud_to_image) < 1e-9);
            assert!(a.cloud_to_image.translation_error_m(&b.cloud_to_image) < 1e-12);
        }
        write_metadata(&path, &[]).unwrap();
        assert!(read_metadata(&path).unwrap().is_empty());
    }

    #[test]
    fn malformed_entries_name_index_and_key() {
        let mut value = metadata_value(&[pair(0), pair(1)]);
        if let Value::List(items) = &mut value {
            if let Value::Dict(fields) = &mut items[1] {
                fields.retain(|(k, _)| *k != Value::Str("depth_file".into()));
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.pkl");
        pickle::write_file(&path, &value).unwrap();
        let msg = read_metadata(&path).unwrap_err().to_string();
        assert!(
            msg.contains("bad.pkl") && msg.contains("entry 1") && msg.contains("'depth_file'"),
            "{msg}"
        );
        pickle::write_file(&path, &Value::Dict(vec![])).unwrap();
        let msg = read_metadata(&path).unwrap_err().to_string();
        assert!(msg.contains("expected a list of dicts"), "{msg}");
    }

    #[test]
    fn parse_metadata_reads_bytes_and_names_what_is_wrong() {
        let pairs: Vec<MatrPair> = (0..2).map(pair).collect();
        let bytes = pickle::to_bytes(&metadata_value(&pairs));
        let back = parse_metadata(&bytes).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[1].depth_file, pairs[1].depth_file);
        assert!(matches!(
            pairs_from_value(&Value::Int(3)),
            Err(MetadataError::NotAList(r)) if r.contains("found int")
        ));
        assert!(matches!(
            pairs_from_value(&Value::List(vec![Value::None])),
            Err(MetadataError::Entry { index: 0, reason }) if reason.contains("found None")
        ));
        assert!(matches!(
            parse_metadata(b"\x80\x02"),
            Err(MetadataError::NotAList(r)) if r.contains("byte 2")
        ));
    }
}
