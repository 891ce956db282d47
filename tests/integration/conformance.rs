//! Every registered method passes the conformance suite; broken learners are caught.
use lifelong_bench::conformance::check_method;
use lifelong_bench::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};

#[test]
fn every_registered_method_conforms_with_default_parameters() {
    let reg = Registry::builtin();
    assert!(reg.names().len() >= 2);
    for spec in reg.specs() {
        if spec.name == "external" {
            // Needs a command to run: the_external_python_example_conforms checks it.
            continue;
        }
        let violations = check_method(spec, &toml::Table::new()).unwrap_or_else(|e| panic!("{}: {e}", spec.name));
        assert!(violations.is_empty(), "method `{}` violates the Learner contract: {violations:#?}", spec.name);
    }
}

/// A deliberately broken method: rows not normalized, output depends on how often
/// `describe` was called (impure), and the state after training depends on a global counter
/// (not deterministic for a seed).
struct Broken {
    calls: AtomicU64,
    trained: u64,
    mode: String,
}

static GLOBAL: AtomicU64 = AtomicU64::new(0);

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct BrokenParams {
    mode: String,
}

impl MethodParams for BrokenParams {
    const DOCS: &'static [(&'static str, &'static str)] = &[("mode", "which rule to break")];
}

impl Method for Broken {
    type Params = BrokenParams;
    const NAME: &'static str = "broken";
    const SUMMARY: &'static str = "breaks the contract on purpose";
    fn build(p: BrokenParams, _ctx: &BuildCtx) -> Result<Self> {
        Ok(Broken { calls: AtomicU64::new(0), trained: 0, mode: p.mode })
    }
}

impl Learner for Broken {
    fn name(&self) -> &str {
        "broken"
    }
    fn descriptor_dim(&self) -> usize {
        2
    }
    fn train_epoch(&mut self, _s: &Segment, _c: &mut TrainCtx) -> Result<EpochStats> {
        self.trained += if self.mode == "nondeterministic" { GLOBAL.fetch_add(1, Ordering::SeqCst) } else { 1 };
        Ok(EpochStats::default())
    }
    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        let n = self.calls.fetch_add(1, Ordering::SeqCst);
        let mut d = Descriptors::zeros(frames.len(), 2);
        for i in 0..frames.len() {
            let a = match self.mode.as_str() {
                "impure" => n as f32,
                _ => self.trained as f32,
            };
            d.row_mut(i).copy_from_slice(&[a.cos(), a.sin()]);
            if self.mode == "unnormalized" {
                d.row_mut(i)[0] = 3.0;
            }
        }
        Ok(d)
    }
}

fn violations(mode: &str) -> Vec<String> {
    let reg = Registry::builtin().with::<Broken>();
    let params: toml::Table = toml::from_str(&format!("mode = \"{mode}\"")).unwrap();
    check_method(reg.get("broken").unwrap(), &params).unwrap()
}

#[test]
fn a_correct_mode_of_the_test_learner_passes() {
    assert_eq!(violations("ok"), Vec::<String>::new());
}

#[test]
fn unnormalized_rows_are_caught() {
    assert!(violations("unnormalized").iter().any(|v| v.contains("L2 norm")), "{:?}", violations("unnormalized"));
}

#[test]
fn impure_describe_is_caught() {
    assert!(violations("impure").iter().any(|v| v.contains("twice")), "{:?}", violations("impure"));
}

#[test]
fn nondeterminism_is_caught() {
    assert!(violations("nondeterministic").iter().any(|v| v.contains("not deterministic")));
}

/// Every method variant of the committed City and Campus protocols (parameters merged as
/// the protocol loader merges them) passes the suite: the ablations too.
#[test]
fn every_protocol_variant_conforms() {
    let reg = Registry::builtin();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("protocols");
    let mut checked = 0;
    for file in ["city.toml", "campus.toml", "paper/city.toml", "paper/campus.toml"] {
        let text = std::fs::read_to_string(root.join(file)).unwrap();
        let doc: toml::Table = text.parse().unwrap();
        for (label, section) in doc["methods"].as_table().unwrap() {
            let mut base = section.as_table().unwrap().clone();
            let kind = base.remove("kind").map(|k| k.as_str().unwrap().to_string()).unwrap_or(label.clone());
            let variants = base.remove("variants").map(|v| v.as_table().unwrap().clone()).unwrap_or_default();
            let spec = reg.get(&kind).unwrap_or_else(|| panic!("{file}: unknown method {kind}"));
            for (vname, overrides) in variants {
                let mut params = base.clone();
                params.extend(overrides.as_table().unwrap().clone());
                let v = check_method(spec, &params).unwrap_or_else(|e| panic!("{file} {label}/{vname}: {e}"));
                assert!(v.is_empty(), "{file} {label}/{vname}: {v:#?}");
                checked += 1;
            }
        }
    }
    assert!(checked >= 8, "the protocols hold the four bioslam ablations each ({checked} variants checked)");
}

/// The external method with the Python `raw` client (clients/python/examples) passes the
/// same suite as every built-in method.
#[test]
fn the_external_python_example_conforms() {
    let reg = Registry::builtin();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut params = toml::Table::new();
    params.insert(
        "command".into(),
        toml::Value::Array(vec![
            toml::Value::String("python3".into()),
            toml::Value::String(root.join("clients/python/examples/raw.py").display().to_string()),
        ]),
    );
    let v = check_method(reg.get("external").unwrap(), &params).unwrap();
    assert!(v.is_empty(), "{v:#?}");
}
