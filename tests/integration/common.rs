//! Shared by the runner's tests (`tests/integration/runner.rs`, `tests/resources.rs`): a
//! parameterless method's `Params` and the small toy-city protocol they run.
use lifelong_bench::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoParams {}

impl MethodParams for NoParams {
    const DOCS: &'static [(&'static str, &'static str)] = &[];
}

/// Writes `p.toml` in `dir`: the toy city (3 areas, segments of 6 frames, 2 epochs each,
/// seeds 3 and 4) with the `[[methods]]` tables given.
pub fn write_protocol(dir: &Path, methods: &str) -> PathBuf {
    let p = dir.join("p.toml");
    let text = format!(
        "name = \"t\"\ndatasets_file = \"{}\"\ndataset = \"toy-city-small\"\ndomains = [\"area1\", \"area2\", \"area3\"]\n\
         segment_length = 6\nepochs_per_segment = 2\neval_every = 3\nrecall_k = 8\nseeds = [3, 4]\n{methods}",
        repo().join("datasets.toml").display()
    );
    std::fs::write(&p, text).unwrap();
    p
}
