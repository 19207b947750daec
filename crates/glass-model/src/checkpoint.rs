//! Checkpoints: safetensors files whose metadata carries the config, so that a checkpoint is
//! self-describing (including the calibrated neighbour limits).
//!
//! # Name map
//!
//! Our parameter names ARE the reference's state-dict keys: every module stores its weights under
//! the PyTorch attribute path (`img_backbone.encoder2.0.conv1.conv.weight`,
//! `pcd_backbone.encoder1_2.conv.conv.weights`, `transformer.transformer.3.attention.attention.
//! q_token_layer.bias`, `img_pyramid.latent_1.weight`, ...), including the KPConv buffers
//! `*.kernel_points`. [`reference_to_glass_name`] therefore only
//! - strips a leading `module.` (a state dict saved from `nn.DataParallel`), and
//! - drops the keys that are not weights of the network (`num_batches_tracked` counters, which
//!   2D3D-MATR does not have since it uses GroupNorm, and nothing else).
//!
//! A 2D3D-MATR `.pth` checkpoint (a pickled dict whose `model` entry is the state dict) is turned
//! into a plain safetensors state dict by `scripts/convert_checkpoint.py` (it needs torch to
//! unpickle); [`import_reference_state_dict`] then checks it against a config and writes our
//! checkpoint.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use tch::{Device, Kind, Tensor};

use crate::config::MatrConfig;
use crate::error::{ModelError, Result};
use crate::model::Matr;

/// Metadata key of the config (TOML text).
pub const CONFIG_KEY: &str = "glass.config";
/// Metadata key of the format tag.
pub const FORMAT_KEY: &str = "glass.format";
/// Format tag of a glass 2D3D-MATR checkpoint.
pub const FORMAT_MATR_V1: &str = "glass-matr/1";

/// The glass name of a reference state-dict key, or `None` for keys that are not weights.
pub fn reference_to_glass_name(key: &str) -> Option<String> {
    let key = key.strip_prefix("module.").unwrap_or(key);
    if key.ends_with("num_batches_tracked") {
        return None;
    }
    Some(key.to_string())
}

/// The tensors and metadata of a safetensors file.
#[derive(Debug)]
pub struct TensorFile {
    /// Named tensors (CPU, float unless the file held integers).
    pub tensors: BTreeMap<String, Tensor>,
    /// The file's metadata (empty when none).
    pub metadata: HashMap<String, String>,
}

fn ckpt_err(path: &Path, reason: impl Into<String>) -> ModelError {
    ModelError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// One tensor of a safetensors header: its dtype, shape and the range of its bytes in the
/// data section.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorEntry {
    pub name: String,
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    /// Byte range in the data section (after the header).
    pub data: std::ops::Range<usize>,
}

/// The checked header of a safetensors file (no tensor made).
#[derive(Debug, Clone)]
pub struct TensorFileHeader {
    /// The tensors, by name.
    pub tensors: Vec<TensorEntry>,
    /// The file's metadata (empty when none).
    pub metadata: HashMap<String, String>,
    /// The embedded config ([`CONFIG_KEY`]), when the file has one.
    pub config: Option<MatrConfig>,
}

/// Parses and checks the header of safetensors bytes without making tensors: the header
/// length, the JSON, every tensor's data offsets against its shape and dtype and against the
/// bytes there are (all by `safetensors`), the dtypes [`read_tensor_file`] reads, dimensions
/// that libtorch can take (`i64`), and the embedded config through
/// [`MatrConfig::from_toml_str`]. The error says what is wrong.
pub fn parse_tensor_file_header(bytes: &[u8]) -> std::result::Result<TensorFileHeader, String> {
    let (_, meta) =
        SafeTensors::read_metadata(bytes).map_err(|e| format!("not a safetensors file: {e}"))?;
    let mut tensors: Vec<TensorEntry> = meta
        .tensors()
        .into_iter()
        .map(|(name, info)| TensorEntry {
            name,
            dtype: info.dtype,
            shape: info.shape.clone(),
            data: info.data_offsets.0..info.data_offsets.1,
        })
        .collect();
    tensors.sort_by(|a, b| a.name.cmp(&b.name));
    for t in &tensors {
        if !matches!(
            t.dtype,
            Dtype::F32 | Dtype::F64 | Dtype::F16 | Dtype::BF16 | Dtype::I64
        ) {
            return Err(format!(
                "tensor {}: unsupported dtype {:?}",
                t.name, t.dtype
            ));
        }
        // A 0 among the dimensions lets the others be anything; libtorch takes i64 sizes.
        if let Some(d) = t.shape.iter().find(|&&d| i64::try_from(d).is_err()) {
            return Err(format!(
                "tensor {}: dimension {d} of shape {:?} is too large",
                t.name, t.shape
            ));
        }
    }
    let metadata = meta.metadata().clone().unwrap_or_default();
    let config = match metadata.get(CONFIG_KEY) {
        Some(text) => {
            Some(MatrConfig::from_toml_str(text).map_err(|e| format!("embedded config: {e}"))?)
        }
        None => None,
    };
    Ok(TensorFileHeader {
        tensors,
        metadata,
        config,
    })
}

/// Reads a safetensors file. Floating tensors of any precision become f32. The header is
/// checked first ([`parse_tensor_file_header`]), so a bad file fails before any tensor is made.
pub fn read_tensor_file(path: &Path) -> Result<TensorFile> {
    let bytes = std::fs::read(path).map_err(|e| ckpt_err(path, e.to_string()))?;
    let header = parse_tensor_file_header(&bytes).map_err(|reason| ckpt_err(path, reason))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| ckpt_err(path, e.to_string()))?;
    let mut tensors = BTreeMap::new();
    for entry in &header.tensors {
        let view = st
            .tensor(&entry.name)
            .map_err(|e| ckpt_err(path, format!("tensor {}: {e}", entry.name)))?;
        let (kind, to_float) = match entry.dtype {
            Dtype::F32 => (Kind::Float, false),
            Dtype::F64 => (Kind::Double, true),
            Dtype::F16 => (Kind::Half, true),
            Dtype::BF16 => (Kind::BFloat16, true),
            Dtype::I64 => (Kind::Int64, false),
            other => {
                return Err(ckpt_err(
                    path,
                    format!("tensor {}: unsupported dtype {other:?}", entry.name),
                ))
            }
        };
        // parse_tensor_file_header checked that every dimension fits in an i64.
        let shape: Vec<i64> = entry.shape.iter().map(|&d| d as i64).collect();
        let mut t = Tensor::f_from_data_size(view.data(), &shape, kind)?;
        if to_float {
            t = t.to_kind(Kind::Float);
        }
        tensors.insert(entry.name.clone(), t);
    }
    Ok(TensorFile {
        tensors,
        metadata: header.metadata,
    })
}

/// Writes named tensors with metadata as safetensors, atomically (a temporary file renamed into
/// place) and with a canonical header, so that equal tensors and metadata give equal bytes.
pub fn write_tensor_file(
    path: &Path,
    tensors: &BTreeMap<String, Tensor>,
    metadata: HashMap<String, String>,
) -> Result<()> {
    let mut buffers = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        let t = t.to_device(Device::Cpu).contiguous();
        let dtype = match t.kind() {
            Kind::Float => Dtype::F32,
            Kind::Int64 => Dtype::I64,
            other => {
                return Err(ckpt_err(
                    path,
                    format!("tensor {name}: cannot write kind {other:?}"),
                ))
            }
        };
        let numel = t.numel();
        let mut data = vec![0u8; numel * t.kind().elt_size_in_bytes()];
        t.f_copy_data_u8(&mut data, numel)?;
        let shape: Vec<usize> = t.size().iter().map(|&d| d as usize).collect();
        buffers.push((name.clone(), dtype, shape, data));
    }
    let views = buffers
        .iter()
        .map(|(name, dtype, shape, data)| {
            TensorView::new(*dtype, shape.clone(), data)
                .map(|v| (name.clone(), v))
                .map_err(|e| ckpt_err(path, format!("tensor {name}: {e}")))
        })
        .collect::<Result<Vec<_>>>()?;
    let bytes =
        safetensors::serialize(views, Some(metadata)).map_err(|e| ckpt_err(path, e.to_string()))?;
    let bytes = canonical_header(&bytes).map_err(|reason| ckpt_err(path, reason))?;
    glass_data::io::write_atomic(path, &bytes).map_err(|e| ckpt_err(path, e.to_string()))
}

/// The bytes of a safetensors file with the keys of its JSON header sorted. The writer
/// serialises the metadata from a `HashMap`, whose order changes from process to process; the
/// run files of a resumed run must equal those of a straight one byte for byte.
fn canonical_header(bytes: &[u8]) -> std::result::Result<Vec<u8>, String> {
    let malformed = || "the safetensors writer produced a malformed header".to_string();
    let n = bytes
        .get(..8)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map(|b| u64::from_le_bytes(b) as usize)
        .ok_or_else(malformed)?;
    let json = bytes.get(8..8 + n).ok_or_else(malformed)?;
    // serde_json's map is a BTreeMap: serialising the value sorts every object's keys.
    let header: serde_json::Value = serde_json::from_slice(json).map_err(|_| malformed())?;
    let mut text = serde_json::to_vec(&header).map_err(|e| e.to_string())?;
    while !text.len().is_multiple_of(8) {
        text.push(b' ');
    }
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

/// Copies `tensors` into the model's weights after checking that the names and shapes match
/// exactly (strict, both ways). The first problem is reported with the file and tensor name.
pub fn load_weights(
    model: &mut Matr,
    tensors: &BTreeMap<String, Tensor>,
    path: &Path,
) -> Result<()> {
    let mut vars: Vec<(String, Tensor)> = model.var_store().variables().into_iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    for (name, var) in &vars {
        let Some(src) = tensors.get(name) else {
            return Err(ckpt_err(
                path,
                format!("tensor {name} (shape {:?}) is missing: the checkpoint was made for another network or config", var.size()),
            ));
        };
        if src.size() != var.size() {
            return Err(ckpt_err(
                path,
                format!(
                    "tensor {name}: the config needs shape {:?}, the checkpoint has {:?} (was it made with another config?)",
                    var.size(),
                    src.size()
                ),
            ));
        }
    }
    if let Some(extra) = tensors.keys().find(|k| !vars.iter().any(|(n, _)| n == *k)) {
        return Err(ckpt_err(
            path,
            format!("tensor {extra} is not a weight of this network (another architecture?)"),
        ));
    }
    let device = model.device();
    tch::no_grad(|| -> Result<()> {
        for (name, mut var) in vars {
            let src = tensors[&name].to_device(device).to_kind(var.kind());
            var.f_copy_(&src)?;
        }
        Ok(())
    })
}

/// Saves the model's weights and config.
pub fn save(model: &Matr, path: &Path) -> Result<()> {
    let tensors: BTreeMap<String, Tensor> = model.var_store().variables().into_iter().collect();
    let metadata = HashMap::from([
        (FORMAT_KEY.to_string(), FORMAT_MATR_V1.to_string()),
        (CONFIG_KEY.to_string(), model.config().to_toml_string()),
    ]);
    write_tensor_file(path, &tensors, metadata)
}

/// The element-wise mean of several checkpoints' tensors: a uniform weight average of the epochs
/// of one run (or of runs from one start), whose noise from step to step the mean cancels.
/// Float tensors are summed in f64; every file must hold the same names and shapes as the first,
/// and integer tensors must be equal in all of them. The first problem names its file.
pub fn average_tensors(files: &[(&Path, &TensorFile)]) -> Result<BTreeMap<String, Tensor>> {
    let Some(&(first_path, first)) = files.first() else {
        return Err(ModelError::Input("no checkpoint to average".into()));
    };
    // The first name of `a` that `b` lacks (the maps are sorted, so the report is repeatable).
    let missing = |a: &TensorFile, b: &TensorFile| {
        a.tensors
            .keys()
            .find(|k| !b.tensors.contains_key(*k))
            .cloned()
    };
    for &(path, file) in &files[1..] {
        let (lacks, extra) = (missing(first, file), missing(file, first));
        if let Some(name) = lacks.or(extra) {
            let side = if file.tensors.contains_key(&name) {
                "is not in"
            } else {
                "is missing, it is in"
            };
            return Err(ckpt_err(
                path,
                format!(
                    "tensor {name} {side} {}: another network?",
                    first_path.display()
                ),
            ));
        }
    }
    let mut mean = BTreeMap::new();
    for (name, t0) in &first.tensors {
        let integer = t0.kind() == Kind::Int64;
        let mut sum = t0.to_kind(Kind::Double);
        for &(path, file) in &files[1..] {
            let t = &file.tensors[name];
            if t.size() != t0.size() || t.kind() != t0.kind() {
                return Err(ckpt_err(
                    path,
                    format!(
                        "tensor {name}: {:?} {:?}, but {:?} {:?} in {}",
                        t.kind(),
                        t.size(),
                        t0.kind(),
                        t0.size(),
                        first_path.display()
                    ),
                ));
            }
            if integer && !t.equal(t0) {
                return Err(ckpt_err(
                    path,
                    format!(
                        "integer tensor {name} differs from {}'s",
                        first_path.display()
                    ),
                ));
            }
            sum += t.to_kind(Kind::Double);
        }
        let value = if integer {
            t0.shallow_clone()
        } else {
            (sum / files.len() as f64).to_kind(Kind::Float)
        };
        mean.insert(name.clone(), value);
    }
    Ok(mean)
}

/// The config embedded in a checkpoint's metadata.
pub fn embedded_config(file: &TensorFile, path: &Path) -> Result<MatrConfig> {
    let text = file.metadata.get(CONFIG_KEY).ok_or_else(|| {
        ckpt_err(
            path,
            "no embedded config (a raw state dict? import it with a config first)",
        )
    })?;
    MatrConfig::from_toml_str(text).map_err(|e| ckpt_err(path, format!("embedded config: {e}")))
}

/// Loads a glass checkpoint: builds the model from the embedded config, then loads its weights.
pub fn load(path: &Path, device: Device) -> Result<Matr> {
    let file = read_tensor_file(path)?;
    let config = embedded_config(&file, path)?;
    let mut model = Matr::new(&config, device, 0)?;
    load_weights(&mut model, &file.tensors, path)?;
    Ok(model)
}

/// Loads a reference (PyTorch) state dict saved as safetensors into a model built from
/// `config`, through [`reference_to_glass_name`].
pub fn load_reference_state_dict(path: &Path, config: &MatrConfig, device: Device) -> Result<Matr> {
    let file = read_tensor_file(path)?;
    let tensors: BTreeMap<String, Tensor> = file
        .tensors
        .into_iter()
        .filter_map(|(k, t)| reference_to_glass_name(&k).map(|n| (n, t)))
        .collect();
    let mut model = Matr::new(config, device, 0)?;
    load_weights(&mut model, &tensors, path)?;
    Ok(model)
}

/// Converts a reference state dict (safetensors) into a glass checkpoint for `config`.
pub fn import_reference_state_dict(
    input: &Path,
    config: &MatrConfig,
    output: &Path,
) -> Result<PathBuf> {
    let model = load_reference_state_dict(input, config, Device::Cpu)?;
    save(&model, output)?;
    Ok(output.to_path_buf())
}

/// `scripts/convert_checkpoint.py`, embedded so the binary needs no source tree.
pub const CONVERT_SCRIPT: &str = include_str!("../../../scripts/convert_checkpoint.py");

/// The Python that has torch: `$GLASS_TORCH_PYTHON`, `$VIRTUAL_ENV/bin/python` (set by
/// `scripts/env.sh`), `~/.cache/glass/torch-2.13.0/bin/python`, else `python3`.
pub fn torch_python() -> PathBuf {
    if let Some(p) = std::env::var_os("GLASS_TORCH_PYTHON") {
        return PathBuf::from(p);
    }
    let candidates = [
        std::env::var_os("VIRTUAL_ENV").map(|v| PathBuf::from(v).join("bin/python")),
        std::env::var_os("HOME")
            .map(|h| PathBuf::from(h).join(".cache/glass/torch-2.13.0/bin/python")),
    ];
    candidates
        .into_iter()
        .flatten()
        .find(|p| p.is_file())
        .unwrap_or_else(|| PathBuf::from("python3"))
}

/// Runs the embedded converter: a pickled PyTorch checkpoint `input` -> a plain safetensors
/// state dict `output`. `unsafe_pickle` allows a full unpickle (trusted files only).
pub fn pth_to_state_dict(
    python: &Path,
    input: &Path,
    output: &Path,
    unsafe_pickle: bool,
) -> Result<()> {
    let dir = tempfile::tempdir().map_err(|e| ckpt_err(input, format!("temporary folder: {e}")))?;
    let script = dir.path().join("convert_checkpoint.py");
    std::fs::write(&script, CONVERT_SCRIPT).map_err(|e| ckpt_err(&script, e.to_string()))?;
    let mut cmd = std::process::Command::new(python);
    cmd.arg(&script).arg(input).arg(output);
    if unsafe_pickle {
        cmd.arg("--unsafe-pickle");
    }
    let out = cmd.output().map_err(|e| {
        ckpt_err(
            input,
            format!(
                "cannot run {} (a Python with torch is needed to read .pth files): {e}",
                python.display()
            ),
        )
    })?;
    if !out.status.success() {
        return Err(ckpt_err(
            input,
            format!(
                "the converter ({}) failed: {}",
                python.display(),
                String::from_utf8_lossy(&out.stderr).trim()
            ),
        ));
    }
    Ok(())
}

/// `glass convert-checkpoint`: a 2D3D-MATR checkpoint (`.pth` via [`pth_to_state_dict`], or an
/// already exported `.safetensors` state dict) -> a glass checkpoint for `config` at `output`.
/// Returns the parameter counts of the loaded model.
pub fn convert_reference_checkpoint(
    input: &Path,
    config: &MatrConfig,
    output: &Path,
    python: &Path,
    unsafe_pickle: bool,
) -> Result<crate::model::ParameterCounts> {
    let is_safetensors = input.extension().is_some_and(|e| e == "safetensors");
    let dir = tempfile::tempdir().map_err(|e| ckpt_err(input, format!("temporary folder: {e}")))?;
    let state_dict = if is_safetensors {
        input.to_path_buf()
    } else {
        let path = dir.path().join("state_dict.safetensors");
        pth_to_state_dict(python, input, &path, unsafe_pickle)?;
        path
    };
    let model =
        load_reference_state_dict(&state_dict, config, Device::Cpu).map_err(|e| match e {
            // Name the user's file, not the temporary export.
            ModelError::Checkpoint { reason, .. } => ckpt_err(input, reason),
            other => other,
        })?;
    save(&model, output)?;
    Ok(model.parameter_counts())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Safetensors bytes: the 8-byte header length, the JSON header, the data.
    fn safetensors(header: &str, data: &[u8]) -> Vec<u8> {
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(data);
        bytes
    }

    fn tensor_file(tensors: &[(&str, Tensor)]) -> TensorFile {
        TensorFile {
            tensors: tensors
                .iter()
                .map(|(n, t)| (n.to_string(), t.shallow_clone()))
                .collect(),
            metadata: HashMap::new(),
        }
    }

    #[test]
    fn average_is_the_element_wise_mean_and_keeps_integers() {
        let a = tensor_file(&[
            ("w", Tensor::from_slice(&[1.0f32, 2.0, -4.0])),
            ("n", Tensor::from_slice(&[7i64])),
        ]);
        let b = tensor_file(&[
            ("w", Tensor::from_slice(&[2.0f32, 2.0, 0.5])),
            ("n", Tensor::from_slice(&[7i64])),
        ]);
        let c = tensor_file(&[
            ("w", Tensor::from_slice(&[6.0f32, 2.0, 0.5])),
            ("n", Tensor::from_slice(&[7i64])),
        ]);
        let (pa, pb, pc) = (Path::new("a"), Path::new("b"), Path::new("c"));
        let mean = average_tensors(&[(pa, &a), (pb, &b), (pc, &c)]).unwrap();
        assert_eq!(Vec::<f32>::try_from(&mean["w"]).unwrap(), [3.0, 2.0, -1.0]);
        assert_eq!(mean["w"].kind(), Kind::Float);
        assert_eq!(Vec::<i64>::try_from(&mean["n"]).unwrap(), [7]);
        // The mean of one file is the file.
        let one = average_tensors(&[(pa, &a)]).unwrap();
        assert!(one["w"].equal(&a.tensors["w"]));
    }

    #[test]
    fn average_names_the_file_that_does_not_fit() {
        let a = tensor_file(&[("w", Tensor::from_slice(&[1.0f32, 2.0]))]);
        let shape = tensor_file(&[("w", Tensor::from_slice(&[1.0f32, 2.0, 3.0]))]);
        let name = tensor_file(&[("v", Tensor::from_slice(&[1.0f32, 2.0]))]);
        let extra = tensor_file(&[
            ("w", Tensor::from_slice(&[1.0f32, 2.0])),
            ("x", Tensor::from_slice(&[1.0f32])),
        ]);
        let int_a = tensor_file(&[("n", Tensor::from_slice(&[1i64]))]);
        let int_b = tensor_file(&[("n", Tensor::from_slice(&[2i64]))]);
        let (pa, pb) = (
            Path::new("first.safetensors"),
            Path::new("second.safetensors"),
        );
        for (other, needle) in [(&shape, "[3]"), (&name, "tensor w"), (&extra, "tensor x")] {
            let err = average_tensors(&[(pa, &a), (pb, other)])
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("second.safetensors") && err.contains(needle),
                "{err}"
            );
        }
        let err = average_tensors(&[(pa, &int_a), (pb, &int_b)])
            .unwrap_err()
            .to_string();
        assert!(err.contains("integer tensor n differs"), "{err}");
        assert!(average_tensors(&[]).is_err());
    }

    #[test]
    fn header_parses_names_shapes_offsets_and_the_embedded_config() {
        let toml = MatrConfig::tiny().to_toml_string();
        let header = serde_json::json!({
            "__metadata__": {CONFIG_KEY: toml, FORMAT_KEY: FORMAT_MATR_V1},
            "b": {"dtype": "I64", "shape": [1], "data_offsets": [8, 16]},
            "a": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]},
        })
        .to_string();
        let parsed = parse_tensor_file_header(&safetensors(&header, &[0; 16])).unwrap();
        let names: Vec<&str> = parsed.tensors.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(names, ["a", "b"]);
        assert_eq!(parsed.tensors[1].data, 8..16);
        assert_eq!(parsed.config, Some(MatrConfig::tiny()));
        assert_eq!(parsed.metadata[FORMAT_KEY], FORMAT_MATR_V1);
    }

    #[test]
    fn dimension_beyond_i64_is_an_error_before_any_tensor() {
        // A 0 lets the other dimension be u64::MAX (0 bytes): `d as i64` used to make it -1.
        let header =
            r#"{"t":{"dtype":"F32","shape":[0,18446744073709551615],"data_offsets":[0,0]}}"#;
        let msg = parse_tensor_file_header(&safetensors(header, &[])).unwrap_err();
        assert!(
            msg.contains("tensor t") && msg.contains("too large"),
            "{msg}"
        );
    }

    #[test]
    fn unsupported_dtype_bad_config_and_bad_offsets_are_named() {
        let header = r#"{"t":{"dtype":"U8","shape":[2],"data_offsets":[0,2]}}"#;
        let msg = parse_tensor_file_header(&safetensors(header, &[0; 2])).unwrap_err();
        assert!(msg.contains("unsupported dtype U8"), "{msg}");
        let header = r#"{"__metadata__":{"glass.config":"model = 3"}}"#;
        let msg = parse_tensor_file_header(&safetensors(header, &[])).unwrap_err();
        assert!(msg.contains("embedded config"), "{msg}");
        let header = r#"{"t":{"dtype":"F32","shape":[4],"data_offsets":[0,8]}}"#;
        let msg = parse_tensor_file_header(&safetensors(header, &[0; 8])).unwrap_err();
        assert!(msg.contains("not a safetensors file"), "{msg}");
        let msg = parse_tensor_file_header(&[0xff; 8]).unwrap_err();
        assert!(msg.contains("not a safetensors file"), "{msg}");
    }
}
