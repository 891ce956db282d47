//! Checkpoints of parameters and optimizer state as safetensors bytes.
//!
//! Tensor names: `param/<name>`, `adam.m/<name>`, `adam.v/<name>`; the Adam step count and
//! any caller metadata go in the safetensors header's metadata, as one JSON object.
use crate::error::{Error, Result};
use crate::optim::Adam;
use crate::params::ParamStore;
use crate::tensor::Tensor;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::{BTreeMap, HashMap};

const META_KEY: &str = "lifelong-bench";

fn bytes_of(t: &Tensor) -> Vec<u8> {
    t.data.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Serializes `store` (and `adam` when given) with string metadata and extra tensors
/// (stored under `extra/<name>`: e.g. the kept frames of `joint`).
pub fn save(
    store: &ParamStore,
    adam: Option<&Adam>,
    meta: &[(&str, String)],
    extra: &[(String, &Tensor)],
) -> Result<Vec<u8>> {
    let mut owned: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, t) in extra {
        owned.push((format!("extra/{name}"), t.shape.clone(), bytes_of(t)));
    }
    for (i, (name, t)) in store.iter().enumerate() {
        owned.push((format!("param/{name}"), t.shape.clone(), bytes_of(t)));
        if let Some(a) = adam {
            owned.push((format!("adam.m/{name}"), t.shape.clone(), bytes_of(&a.m[i])));
            owned.push((format!("adam.v/{name}"), t.shape.clone(), bytes_of(&a.v[i])));
        }
    }
    // One header entry holding an ordered map: the bytes are the same for the same state
    // (a HashMap of several entries would serialize in random order).
    let mut ordered: BTreeMap<String, String> = meta.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    if let Some(a) = adam {
        ordered.insert("adam.step".into(), a.step.to_string());
    }
    let json = serde_json::to_string(&ordered).map_err(|e| Error(format!("checkpoint: {e}")))?;
    let info: HashMap<String, String> = [(META_KEY.to_string(), json)].into_iter().collect();
    let views = owned
        .iter()
        .map(|(n, s, b)| TensorView::new(Dtype::F32, s.clone(), b).map(|v| (n.clone(), v)))
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| Error(format!("checkpoint: {e}")))?;
    safetensors::serialize(views, Some(info)).map_err(|e| Error(format!("checkpoint: {e}")))
}

fn read_into(st: &SafeTensors, name: &str, dst: &mut Tensor) -> Result<()> {
    let v = st.tensor(name).map_err(|e| Error(format!("checkpoint: tensor `{name}`: {e}")))?;
    if v.dtype() != Dtype::F32 || v.shape() != dst.shape.as_slice() {
        return Err(Error(format!(
            "checkpoint: tensor `{name}` is {:?} {:?}, expected F32 {:?}",
            v.dtype(),
            v.shape(),
            dst.shape
        )));
    }
    for (d, c) in dst.data.iter_mut().zip(v.data().chunks_exact(4)) {
        *d = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
    }
    Ok(())
}

/// What [`load`] returns besides the restored parameters.
#[derive(Debug, Clone, Default)]
pub struct Loaded {
    pub meta: HashMap<String, String>,
    pub extra: HashMap<String, Tensor>,
}

/// Restores parameters (and Adam state) written by [`save`]; returns metadata and extras.
pub fn load(bytes: &[u8], store: &mut ParamStore, mut adam: Option<&mut Adam>) -> Result<Loaded> {
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| Error(format!("checkpoint header: {e}")))?;
    let meta: HashMap<String, String> = match header.metadata().as_ref().and_then(|m| m.get(META_KEY)) {
        Some(json) => serde_json::from_str(json).map_err(|e| Error(format!("checkpoint metadata: {e}")))?,
        None => HashMap::new(),
    };
    let st = SafeTensors::deserialize(bytes).map_err(|e| Error(format!("checkpoint: {e}")))?;
    let ids: Vec<_> = store.ids().collect();
    for id in ids {
        let name = store.name(id).to_string();
        read_into(&st, &format!("param/{name}"), store.value_mut(id))?;
        if let Some(a) = adam.as_deref_mut() {
            read_into(&st, &format!("adam.m/{name}"), &mut a.m[id.0])?;
            read_into(&st, &format!("adam.v/{name}"), &mut a.v[id.0])?;
        }
    }
    if let Some(a) = adam {
        a.step = meta
            .get("adam.step")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| Error("checkpoint: no Adam step count".into()))?;
    }
    let mut extra = HashMap::new();
    for (name, view) in st.tensors() {
        if let Some(short) = name.strip_prefix("extra/") {
            let mut t = Tensor::zeros(view.shape());
            read_into(&st, &name, &mut t)?;
            extra.insert(short.to_string(), t);
        }
    }
    Ok(Loaded { meta, extra })
}
