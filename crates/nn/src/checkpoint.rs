//! Checkpoints of parameters and optimizer state in the safetensors format, written to
//! and read from a stream: a checkpoint never holds a second copy of the state in memory.
//!
//! Tensor names: `param/<name>`, `adam.m/<name>`, `adam.v/<name>`, `extra/<name>`; the
//! Adam step count and any caller metadata go in the safetensors header's metadata, as one
//! JSON object. The layout is safetensors' own (an 8-byte little-endian header length,
//! the JSON header padded with spaces to a multiple of 8 bytes, then the tensors' bytes in
//! header order, tensors sorted by name): files written before the streaming writer (by
//! the `safetensors` crate) read back the same way, and the `safetensors` crate reads
//! these.
use crate::error::{Error, Result};
use crate::optim::Adam;
use crate::params::{ParamId, ParamStore};
use crate::tensor::Tensor;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::{Read, Write};

const META_KEY: &str = "lifelong-bench";

/// The longest header accepted (a checkpoint's header lists a few hundred tensors).
const MAX_HEADER: u64 = 100 << 20;

/// An extra tensor to write: its shape and its values in row-major order, as slices
/// written one after another (e.g. one per memory trace: no copy into one buffer).
pub struct Extra<'a> {
    pub name: String,
    pub shape: Vec<usize>,
    pub parts: Vec<&'a [f32]>,
}

impl<'a> Extra<'a> {
    /// An extra tensor held in one [`Tensor`].
    pub fn tensor(name: impl Into<String>, t: &'a Tensor) -> Extra<'a> {
        Extra { name: name.into(), shape: t.shape.clone(), parts: vec![&t.data] }
    }
}

fn io(e: std::io::Error) -> Error {
    Error(format!("checkpoint: {e}"))
}

/// Writes `store` (and `adam` when given) with string metadata and extra tensors (stored
/// under `extra/<name>`: e.g. the kept frames of `joint`, the memory codes of BioSLAM) to
/// `w`, in bounded memory (values are converted in chunks of 16 Ki).
pub fn save_to(
    w: &mut dyn Write,
    store: &ParamStore,
    adam: Option<&Adam>,
    meta: &[(&str, String)],
    extra: &[Extra],
) -> Result<()> {
    let mut tensors: BTreeMap<String, (Vec<usize>, Vec<&[f32]>)> = BTreeMap::new();
    for e in extra {
        let n: usize = e.shape.iter().product();
        let have: usize = e.parts.iter().map(|p| p.len()).sum();
        if n != have {
            return Err(Error(format!("checkpoint: extra `{}` of shape {:?} given {have} values", e.name, e.shape)));
        }
        tensors.insert(format!("extra/{}", e.name), (e.shape.clone(), e.parts.clone()));
    }
    for (i, (name, t)) in store.iter().enumerate() {
        tensors.insert(format!("param/{name}"), (t.shape.clone(), vec![&t.data[..]]));
        if let Some(a) = adam {
            tensors.insert(format!("adam.m/{name}"), (t.shape.clone(), vec![&a.m[i].data[..]]));
            tensors.insert(format!("adam.v/{name}"), (t.shape.clone(), vec![&a.v[i].data[..]]));
        }
    }
    // The metadata: one header entry holding an ordered map, so that the same state gives
    // the same bytes.
    let mut ordered: BTreeMap<String, String> = meta.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    if let Some(a) = adam {
        ordered.insert("adam.step".into(), a.step.to_string());
    }
    let meta_json = serde_json::to_string(&ordered).map_err(|e| Error(format!("checkpoint: {e}")))?;
    let mut header = serde_json::Map::new();
    header.insert("__metadata__".into(), serde_json::json!({ META_KEY: meta_json }));
    let mut offset = 0usize;
    for (name, (shape, parts)) in &tensors {
        let bytes = 4 * parts.iter().map(|p| p.len()).sum::<usize>();
        header.insert(
            name.clone(),
            serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [offset, offset + bytes]}),
        );
        offset += bytes;
    }
    let mut text = serde_json::to_string(&header).map_err(|e| Error(format!("checkpoint: {e}")))?.into_bytes();
    while text.len() % 8 != 0 {
        text.push(b' ');
    }
    w.write_all(&(text.len() as u64).to_le_bytes()).map_err(io)?;
    w.write_all(&text).map_err(io)?;
    let mut buf = Vec::with_capacity(4 << 14);
    for (_, parts) in tensors.values() {
        for part in parts {
            for chunk in part.chunks(1 << 14) {
                buf.clear();
                chunk.iter().for_each(|v| buf.extend_from_slice(&v.to_le_bytes()));
                w.write_all(&buf).map_err(io)?;
            }
        }
    }
    w.flush().map_err(io)
}

/// [`save_to`] into a byte vector.
pub fn save(store: &ParamStore, adam: Option<&Adam>, meta: &[(&str, String)], extra: &[Extra]) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    save_to(&mut out, store, adam, meta, extra)?;
    Ok(out)
}

/// One tensor of a checkpoint's header.
struct Entry {
    name: String,
    shape: Vec<usize>,
    begin: u64,
    end: u64,
}

/// Reads `dst.len()` f32 values (little-endian) from `r` into `dst`, in chunks.
fn read_values(r: &mut dyn Read, dst: &mut [f32]) -> Result<()> {
    let mut buf = vec![0u8; 4 << 14];
    for chunk in dst.chunks_mut(1 << 14) {
        let bytes = &mut buf[..4 * chunk.len()];
        r.read_exact(bytes).map_err(|e| Error(format!("checkpoint: truncated tensor data ({e})")))?;
        for (d, c) in chunk.iter_mut().zip(bytes.chunks_exact(4)) {
            *d = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
    }
    Ok(())
}

/// What [`load`] returns besides the restored parameters.
#[derive(Debug, Clone, Default)]
pub struct Loaded {
    pub meta: HashMap<String, String>,
    pub extra: HashMap<String, Tensor>,
}

/// Restores parameters (and Adam state) from a checkpoint read from `r` (written by
/// [`save_to`], or by the `safetensors` crate as earlier builds did); returns the metadata
/// and the extra tensors. Tensors are read in file order straight into their destination.
pub fn load_from(r: &mut dyn Read, store: &mut ParamStore, mut adam: Option<&mut Adam>) -> Result<Loaded> {
    let mut len = [0u8; 8];
    r.read_exact(&mut len).map_err(|_| Error("checkpoint header: too short to be a checkpoint".into()))?;
    let len = u64::from_le_bytes(len);
    if len > MAX_HEADER {
        return Err(Error(format!("checkpoint header: {len} bytes, not a checkpoint")));
    }
    let mut text = vec![0u8; len as usize];
    r.read_exact(&mut text).map_err(|_| Error("checkpoint header: truncated".into()))?;
    let header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&text).map_err(|e| Error(format!("checkpoint header: {e}")))?;
    let mut meta: HashMap<String, String> = HashMap::new();
    let mut entries = Vec::new();
    for (name, v) in &header {
        if name == "__metadata__" {
            if let Some(json) = v.get(META_KEY).and_then(|j| j.as_str()) {
                meta = serde_json::from_str(json).map_err(|e| Error(format!("checkpoint metadata: {e}")))?;
            }
            continue;
        }
        let bad = || Error(format!("checkpoint header: tensor `{name}` is malformed"));
        if v.get("dtype").and_then(|d| d.as_str()) != Some("F32") {
            return Err(Error(format!("checkpoint: tensor `{name}` is not F32")));
        }
        let shape: Vec<usize> = serde_json::from_value(v.get("shape").cloned().ok_or_else(bad)?).map_err(|_| bad())?;
        let off: [u64; 2] =
            serde_json::from_value(v.get("data_offsets").cloned().ok_or_else(bad)?).map_err(|_| bad())?;
        let n = shape.iter().try_fold(1u64, |a, &d| a.checked_mul(d as u64)).ok_or_else(bad)?;
        if off[1] < off[0] || off[1] - off[0] != 4 * n {
            return Err(bad());
        }
        entries.push(Entry { name: name.clone(), shape, begin: off[0], end: off[1] });
    }
    entries.sort_by_key(|e| e.begin);
    let wanted: HashMap<String, usize> = store.ids().map(|id| (store.name(id).to_string(), id.0)).collect();
    let mut seen = HashSet::new();
    let mut extra = HashMap::new();
    let mut at = 0u64;
    for e in &entries {
        if e.begin != at {
            return Err(Error(format!("checkpoint: tensor `{}` does not follow the previous one", e.name)));
        }
        at = e.end;
        let (kind, short) = e.name.split_once('/').unwrap_or(("", e.name.as_str()));
        let dst: Option<&mut Tensor> = match (kind, wanted.get(short)) {
            ("param", Some(&i)) => Some(store.value_mut(ParamId(i))),
            ("adam.m", Some(&i)) => adam.as_deref_mut().map(|a| &mut a.m[i]),
            ("adam.v", Some(&i)) => adam.as_deref_mut().map(|a| &mut a.v[i]),
            _ => None,
        };
        match dst {
            Some(t) => {
                if t.shape != e.shape {
                    return Err(Error(format!(
                        "checkpoint: tensor `{}` is {:?}, expected {:?}",
                        e.name, e.shape, t.shape
                    )));
                }
                read_values(r, &mut t.data)?;
                seen.insert(e.name.clone());
            }
            None if kind == "extra" => {
                let mut t = Tensor::zeros(&e.shape);
                read_values(r, &mut t.data)?;
                extra.insert(short.to_string(), t);
            }
            None => {
                // A tensor this learner does not hold (an Adam moment without Adam): skipped.
                let skipped = std::io::copy(&mut r.take(e.end - e.begin), &mut std::io::sink()).map_err(io)?;
                if skipped != e.end - e.begin {
                    return Err(Error(format!("checkpoint: truncated tensor data of `{}`", e.name)));
                }
            }
        }
    }
    for id in store.ids() {
        let name = store.name(id);
        let mut need = vec![format!("param/{name}")];
        if adam.is_some() {
            need.push(format!("adam.m/{name}"));
            need.push(format!("adam.v/{name}"));
        }
        if let Some(missing) = need.into_iter().find(|n| !seen.contains(n)) {
            return Err(Error(format!("checkpoint: tensor `{missing}` not found")));
        }
    }
    if let Some(a) = adam {
        a.step = meta
            .get("adam.step")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| Error("checkpoint: no Adam step count".into()))?;
    }
    Ok(Loaded { meta, extra })
}

/// [`load_from`] a byte slice.
pub fn load(bytes: &[u8], store: &mut ParamStore, adam: Option<&mut Adam>) -> Result<Loaded> {
    load_from(&mut &bytes[..], store, adam)
}

#[cfg(test)]
mod tests {
    use super::*;
    use safetensors::tensor::{Dtype, SafeTensors, TensorView};

    fn store() -> ParamStore {
        let mut s = ParamStore::default();
        s.add("w", Tensor::new(&[2, 3], vec![1.0, -2.0, 3.5, 0.25, 5.0, -6.0]));
        s.add("b", Tensor::new(&[2], vec![0.5, -0.5]));
        s
    }

    #[test]
    fn the_streamed_file_is_safetensors_and_round_trips() {
        let s = store();
        let codes = [vec![1.0f32, 2.0], vec![3.0, 4.0], vec![5.0, 6.0]];
        let parts: Vec<&[f32]> = codes.iter().map(|c| &c[..]).collect();
        let extra = [Extra { name: "codes".into(), shape: vec![3, 2], parts }];
        let bytes = save(&s, None, &[("k", "v".to_string())], &extra).unwrap();
        // The `safetensors` crate reads it: the layout is theirs.
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let v = st.tensor("extra/codes").unwrap();
        assert_eq!(v.shape(), &[3, 2]);
        let vals: Vec<f32> = v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        assert_eq!(vals, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!((8 + u64::from_le_bytes(bytes[..8].try_into().unwrap())) % 8, 0, "header padded to 8 bytes");
        // And back.
        let mut t = store();
        t.value_mut(ParamId(0)).data.iter_mut().for_each(|v| *v = 0.0);
        let loaded = load(&bytes, &mut t, None).unwrap();
        assert_eq!(t.value(ParamId(0)).data, s.value(ParamId(0)).data);
        assert_eq!(loaded.meta.get("k").map(String::as_str), Some("v"));
        assert_eq!(loaded.extra["codes"].data, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        // The same state gives the same bytes.
        let again = save(&s, None, &[("k", "v".to_string())], &extra).unwrap();
        assert_eq!(bytes, again);
    }

    #[test]
    fn a_checkpoint_written_by_the_safetensors_crate_loads() {
        // What earlier builds wrote: safetensors::serialize of the same names.
        let s = store();
        let bytes_of = |t: &Tensor| t.data.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>();
        let (w, b) = (bytes_of(s.value(ParamId(0))), bytes_of(s.value(ParamId(1))));
        let views = vec![
            ("param/w".to_string(), TensorView::new(Dtype::F32, vec![2, 3], &w).unwrap()),
            ("param/b".to_string(), TensorView::new(Dtype::F32, vec![2], &b).unwrap()),
        ];
        let meta: HashMap<String, String> = [(META_KEY.to_string(), r#"{"k":"old"}"#.to_string())].into();
        let old = safetensors::serialize(views, Some(meta)).unwrap();
        let mut t = store();
        t.value_mut(ParamId(1)).data = vec![9.0, 9.0];
        let loaded = load(&old, &mut t, None).unwrap();
        assert_eq!(t.value(ParamId(1)).data, vec![0.5, -0.5]);
        assert_eq!(loaded.meta["k"], "old");
    }

    #[test]
    fn truncated_or_foreign_bytes_are_refused_with_a_message() {
        let s = store();
        let bytes = save(&s, None, &[], &[]).unwrap();
        let mut t = store();
        let e = load(&bytes[..bytes.len() - 3], &mut t, None).unwrap_err();
        assert!(e.0.contains("truncated"), "{}", e.0);
        assert!(load(b"not a checkpoint", &mut t, None).is_err());
        assert!(load(&[1, 2], &mut t, None).unwrap_err().0.contains("too short"));
        // A checkpoint of another network: a parameter is missing.
        let mut other = ParamStore::default();
        other.add("w", Tensor::new(&[2, 3], vec![0.0; 6]));
        let e = load(&save(&other, None, &[], &[]).unwrap(), &mut t, None).unwrap_err();
        assert!(e.0.contains("param/b"), "{}", e.0);
    }
}
