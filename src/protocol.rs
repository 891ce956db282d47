//! Protocol files: what to run (dataset, domain stream, schedule, seeds, methods).
//!
//! ```toml
//! name = "smoke"
//! dataset = "toy-city"            # an entry of datasets.toml
//! domains = ["area1", "area2"]    # the stream, in order
//! epochs_per_segment = 2
//! [methods.raw]                   # label; `kind` defaults to the label
//! [methods.fft]
//! kind = "row-fft"
//! harmonics = 8
//! [methods.fft.variants.no-dc]    # a variant: parameter overrides
//! drop_dc = true
//! ```
//! Unknown keys are errors that name the file and line. Every method runs its base
//! variant (`default`) and each listed variant.
use crate::data::{Dataset, Split, DEFAULT_NEGATIVE_RADIUS_M, DEFAULT_POSITIVE_RADIUS_M};
use crate::error::{Error, Result};
use crate::registry::Registry;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Name of the base variant of every method.
pub const DEFAULT_VARIANT: &str = "default";

/// The protocol file as written (serde, unknown keys rejected).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ProtocolFile {
    name: String,
    #[serde(default)]
    description: String,
    dataset: String,
    datasets_file: Option<PathBuf>,
    domains: Vec<String>,
    #[serde(default)]
    segment_length: usize,
    #[serde(default)]
    trajectories_per_domain: usize,
    epochs_per_segment: u32,
    eval_every: Option<u32>,
    #[serde(default = "default_recall_k")]
    recall_k: usize,
    #[serde(default = "default_seeds")]
    seeds: Vec<u64>,
    #[serde(default = "default_positive")]
    positive_radius_m: f64,
    #[serde(default = "default_negative")]
    negative_radius_m: f64,
    #[serde(default = "default_output_dir")]
    output_dir: PathBuf,
    #[serde(default)]
    methods: toml::Table,
    /// Methods of the comparison this protocol leaves out, each with the reason (the
    /// report prints them), e.g. `not_run = { scan-context = "LiDAR only" }`.
    #[serde(default)]
    not_run: std::collections::BTreeMap<String, String>,
}

fn default_recall_k() -> usize {
    25
}
fn default_seeds() -> Vec<u64> {
    vec![0]
}
fn default_positive() -> f64 {
    DEFAULT_POSITIVE_RADIUS_M
}
fn default_negative() -> f64 {
    DEFAULT_NEGATIVE_RADIUS_M
}
fn default_output_dir() -> PathBuf {
    PathBuf::from("reports")
}

/// One method variant to run: a registry method with resolved parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodRun {
    /// The section label (`[methods.<label>]`): the `method` column of every CSV.
    pub label: String,
    /// Registry name of the method.
    pub kind: String,
    /// Variant name (`default` for the base section).
    pub variant: String,
    /// Parameters with every default filled in.
    pub params: toml::Table,
}

/// How a method variant is named in tables, figures and `run.toml`: `label` for the
/// default variant, else `label/variant`.
pub fn variant_key(label: &str, variant: &str) -> String {
    if variant == DEFAULT_VARIANT {
        label.to_string()
    } else {
        format!("{label}/{variant}")
    }
}

impl MethodRun {
    /// [`variant_key`] of this method variant.
    pub fn key(&self) -> String {
        variant_key(&self.label, &self.variant)
    }
}

/// A checked protocol with every default resolved: what `run.toml` records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Protocol {
    pub name: String,
    pub description: String,
    pub dataset: String,
    /// Absolute or cwd-relative path of the datasets file.
    pub datasets_file: PathBuf,
    pub domains: Vec<String>,
    /// Frames of a trajectory's reference visit per segment (0: one segment per trajectory).
    pub segment_length: usize,
    /// Train trajectories streamed per domain, the first ones in dataset order (0: all).
    /// Left out of `run.toml` when 0, so the hash of a protocol without it is unchanged.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub trajectories_per_domain: usize,
    pub epochs_per_segment: u32,
    pub eval_every: u32,
    pub recall_k: usize,
    pub seeds: Vec<u64>,
    pub positive_radius_m: f64,
    pub negative_radius_m: f64,
    pub output_dir: PathBuf,
    pub methods: Vec<MethodRun>,
    /// Methods left out, with the reason. Left out of `run.toml` when empty, so the hash
    /// of a protocol without it is unchanged.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub not_run: std::collections::BTreeMap<String, String>,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// 1-based line where `key = ...` is written, for error messages.
fn key_line(source: &str, key: &str) -> Option<usize> {
    source
        .lines()
        .position(|l| {
            let l = l.trim_start();
            l.strip_prefix(key).is_some_and(|rest| rest.trim_start().starts_with('='))
        })
        .map(|i| i + 1)
}

/// 1-based line of the first `key = ...` at or after line `from` (1-based).
fn key_line_after(source: &str, key: &str, from: usize) -> Option<usize> {
    let rest: String = source.lines().skip(from - 1).collect::<Vec<_>>().join("\n");
    key_line(&rest, key).map(|l| l + from - 1)
}

/// 1-based line of the `[methods.<label>...]` header.
fn method_line(source: &str, label: &str) -> Option<usize> {
    let plain = format!("[methods.{label}");
    let quoted = format!("[methods.\"{label}\"");
    source
        .lines()
        .position(|l| {
            let l = l.trim_start();
            l.starts_with(&plain) || l.starts_with(&quoted)
        })
        .map(|i| i + 1)
}

impl Protocol {
    /// Reads, parses and checks a protocol file against the method registry.
    pub fn load(path: &Path, registry: &Registry) -> Result<Self> {
        let source = std::fs::read_to_string(path)
            .map_err(|e| Error::Protocol { path: path.into(), message: format!("cannot read it: {e}") })?;
        Self::parse(&source, path, registry)
    }

    /// Parses and checks protocol text; `path` names it in errors and anchors relative paths.
    pub fn parse(source: &str, path: &Path, registry: &Registry) -> Result<Self> {
        let err = |message: String| Error::Protocol { path: path.into(), message };
        let at = |key: &str| key_line(source, key).map(|l| format!("line {l}: ")).unwrap_or_default();
        let file: ProtocolFile = toml::from_str(source).map_err(|e| err(e.to_string().trim_end().to_string()))?;

        if file.name.trim().is_empty() || file.name.contains(['/', '\\']) {
            return Err(err(format!("{}`name` must be a non-empty name without slashes", at("name"))));
        }
        if file.domains.is_empty() {
            return Err(err(format!("{}`domains` must list at least one domain of the dataset", at("domains"))));
        }
        let mut seen = std::collections::HashSet::new();
        if let Some(d) = file.domains.iter().find(|d| !seen.insert(d.as_str())) {
            return Err(err(format!("{}domain `{d}` is listed twice in `domains`", at("domains"))));
        }
        if file.epochs_per_segment == 0 {
            return Err(err(format!(
                "{}`epochs_per_segment` must be ≥ 1 (use 1 for training-free methods)",
                at("epochs_per_segment")
            )));
        }
        let eval_every = file.eval_every.unwrap_or(file.epochs_per_segment);
        if eval_every == 0 {
            return Err(err(format!("{}`eval_every` must be ≥ 1 epoch", at("eval_every"))));
        }
        if file.recall_k < 6 {
            return Err(err(format!("{}`recall_k` must be ≥ 6: weighted recall uses recall@1..6", at("recall_k"))));
        }
        if file.seeds.is_empty() {
            return Err(err(format!("{}`seeds` must list at least one seed", at("seeds"))));
        }
        for (m, why) in &file.not_run {
            if registry.require(m).is_err() {
                return Err(err(format!(
                    "{}`not_run` names `{m}`, which is not a method of this build",
                    at("not_run")
                )));
            }
            if file.methods.contains_key(m) {
                return Err(err(format!("{}`not_run` names `{m}`, which [methods.{m}] runs", at("not_run"))));
            }
            if why.trim().is_empty() {
                return Err(err(format!("{}`not_run`: say why `{m}` is not run", at("not_run"))));
            }
        }
        if !(file.positive_radius_m > 0.0 && file.negative_radius_m >= file.positive_radius_m) {
            return Err(err(format!(
                "{}radii must satisfy 0 < positive_radius_m ≤ negative_radius_m (got {} and {})",
                at("positive_radius_m"),
                file.positive_radius_m,
                file.negative_radius_m
            )));
        }
        if file.methods.is_empty() {
            return Err(err("no methods: add at least one `[methods.<name>]` section (see `bench methods`)".into()));
        }

        let mut methods = Vec::new();
        for (label, section) in &file.methods {
            let header = method_line(source, label);
            let merr = |m: String| {
                // Point at the offending key when serde names one, else at the section header.
                let key = m.split('`').nth(1).filter(|_| m.starts_with("unknown field") || m.starts_with("invalid"));
                let line = key.and_then(|k| header.and_then(|h| key_line_after(source, k, h))).or(header);
                err(format!("{}[methods.{label}]: {m}", line.map(|l| format!("line {l}: ")).unwrap_or_default()))
            };
            let mut table = section.as_table().cloned().ok_or_else(|| merr("must be a table".into()))?;
            let kind = match table.remove("kind") {
                None => label.clone(),
                Some(toml::Value::String(k)) => k,
                Some(_) => return Err(merr("`kind` must be a string naming a method".into())),
            };
            let spec = registry.require(&kind).map_err(|e| merr(e.to_string()))?;
            let variants = match table.remove("variants") {
                None => toml::Table::new(),
                Some(toml::Value::Table(v)) => v,
                Some(_) => {
                    return Err(merr(
                        "`variants` must be a table of `[methods.<name>.variants.<variant>]` sections".into(),
                    ))
                }
            };
            let resolved =
                spec.resolve(&table).map_err(|m| merr(format!("{m} (parameters of `{kind}`: see `bench methods`)")))?;
            methods.push(MethodRun {
                label: label.clone(),
                kind: kind.clone(),
                variant: DEFAULT_VARIANT.into(),
                params: resolved,
            });
            for (vname, overrides) in &variants {
                let overrides = overrides
                    .as_table()
                    .ok_or_else(|| merr(format!("variant `{vname}` must be a table of parameter overrides")))?;
                if vname == DEFAULT_VARIANT {
                    return Err(merr(format!("`{DEFAULT_VARIANT}` is the base variant's name; choose another")));
                }
                let mut merged = table.clone();
                for (k, v) in overrides {
                    merged.insert(k.clone(), v.clone());
                }
                let resolved = spec.resolve(&merged).map_err(|m| {
                    // `[methods.si.variants.c-0.01]` is TOML for variant `c-0` holding a table `01`.
                    let dotted = overrides.iter().find(|(_, v)| v.is_table()).map(|(k, _)| k);
                    let hint = dotted.map_or(String::new(), |k| {
                        format!(
                            " (a `.` in a section name starts a sub-table: `{vname}.{k}` was read as variant \
                             `{vname}` with a table `{k}`; quote the name, `[methods.{label}.variants.\"{vname}.{k}\"]`, \
                             or leave the dot out)"
                        )
                    });
                    merr(format!("variant `{vname}`: {m}{hint}"))
                })?;
                methods.push(MethodRun {
                    label: label.clone(),
                    kind: kind.clone(),
                    variant: vname.clone(),
                    params: resolved,
                });
            }
        }

        let base = path.parent().unwrap_or(Path::new("."));
        let datasets_file = match &file.datasets_file {
            Some(p) if p.is_absolute() => p.clone(),
            Some(p) => base.join(p),
            None => base.join("..").join("datasets.toml"),
        };
        Ok(Protocol {
            name: file.name,
            description: file.description,
            dataset: file.dataset,
            datasets_file,
            domains: file.domains,
            segment_length: file.segment_length,
            trajectories_per_domain: file.trajectories_per_domain,
            epochs_per_segment: file.epochs_per_segment,
            eval_every,
            recall_k: file.recall_k,
            seeds: file.seeds,
            positive_radius_m: file.positive_radius_m,
            negative_radius_m: file.negative_radius_m,
            output_dir: file.output_dir,
            methods,
            not_run: file.not_run,
        })
    }

    /// Checks the protocol against the dataset it names: every domain exists and has train
    /// trajectories with reference and query visits.
    pub fn check_dataset(&self, dataset: &dyn Dataset, protocol_path: &Path) -> Result<()> {
        let err = |message: String| Error::Protocol { path: protocol_path.into(), message };
        let names: Vec<String> = dataset.domains().into_iter().map(|d| d.name).collect();
        for d in &self.domains {
            if !names.contains(d) {
                return Err(err(format!(
                    "domain `{d}` is not in dataset `{}`; its domains are: {}",
                    self.dataset,
                    names.join(", ")
                )));
            }
            if !dataset.trajectories().iter().any(|t| &t.domain == d && t.split == Split::Train) {
                return Err(err(format!(
                    "domain `{d}` of dataset `{}` has no train trajectory to stream",
                    self.dataset
                )));
            }
        }
        Ok(())
    }

    /// Keeps only the named methods (label or `label/variant`) and seeds.
    pub fn narrow(&mut self, methods: Option<&[String]>, seeds: Option<&[u64]>, path: &Path) -> Result<()> {
        if let Some(wanted) = methods {
            for w in wanted {
                if !self.methods.iter().any(|m| &m.label == w || format!("{}/{}", m.label, m.variant) == *w) {
                    let known: Vec<String> =
                        self.methods.iter().map(|m| format!("{}/{}", m.label, m.variant)).collect();
                    return Err(Error::Protocol {
                        path: path.into(),
                        message: format!("--methods: `{w}` is not in this protocol (it has {})", known.join(", ")),
                    });
                }
            }
            self.methods.retain(|m| wanted.iter().any(|w| &m.label == w || format!("{}/{}", m.label, m.variant) == *w));
        }
        if let Some(s) = seeds {
            if s.is_empty() {
                return Err(Error::Protocol { path: path.into(), message: "--seeds needs at least one seed".into() });
            }
            self.seeds = s.to_vec();
        }
        Ok(())
    }

    /// Total number of training epochs of one cell over the stream, given its segments.
    pub fn epochs_for(&self, segments: usize) -> u64 {
        segments as u64 * self.epochs_per_segment as u64
    }

    /// The resolved protocol as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Hash of the resolved protocol (a resumed run must match it).
    pub fn hash(&self) -> String {
        crate::output::sha256_hex(self.to_toml().as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Protocol> {
        Protocol::parse(text, Path::new("protocols/x.toml"), &Registry::builtin())
    }

    const BASE: &str = "name = \"x\"\ndataset = \"d\"\ndomains = [\"a\", \"b\"]\nepochs_per_segment = 3\n";

    #[test]
    fn defaults_are_resolved() {
        let p = parse(&format!("{BASE}[methods.raw]\n")).unwrap();
        assert_eq!(p.eval_every, 3, "eval_every defaults to epochs_per_segment");
        assert_eq!((p.recall_k, p.seeds.clone(), p.segment_length), (25, vec![0], 0));
        assert_eq!((p.positive_radius_m, p.negative_radius_m), (3.0, 10.0));
        assert_eq!(p.trajectories_per_domain, 0);
        assert!(!p.to_toml().contains("trajectories_per_domain"), "left out at 0: older run hashes stay valid");
        let limited = parse(&format!("{BASE}trajectories_per_domain = 2\n[methods.raw]\n")).unwrap();
        assert_eq!(limited.trajectories_per_domain, 2);
        assert_ne!(limited.hash(), p.hash());
        let back: Protocol = toml::from_str(&limited.to_toml()).unwrap();
        assert_eq!(back, limited);
        assert_eq!(p.datasets_file, Path::new("protocols").join("..").join("datasets.toml"));
        // Method parameters come back with every default filled in.
        assert_eq!(p.methods[0].params.get("height").and_then(|v| v.as_integer()), Some(16));
    }

    #[test]
    fn variants_override_the_base_section() {
        let p = parse(&format!(
            "{BASE}[methods.fft]\nkind = \"row-fft\"\nharmonics = 8\n[methods.fft.variants.no-dc]\ndrop_dc = true\n"
        ))
        .unwrap();
        let names: Vec<(&str, &str)> = p.methods.iter().map(|m| (m.label.as_str(), m.variant.as_str())).collect();
        assert_eq!(names, vec![("fft", "default"), ("fft", "no-dc")]);
        let v = &p.methods[1].params;
        assert_eq!(v.get("harmonics").and_then(|x| x.as_integer()), Some(8), "base value inherited");
        assert_eq!(v.get("drop_dc").and_then(|x| x.as_bool()), Some(true), "override applied");
        assert_eq!(p.methods[0].params.get("drop_dc").and_then(|x| x.as_bool()), Some(false));
    }

    #[test]
    fn bad_values_name_the_line() {
        let e = parse(&format!("{BASE}recall_k = 5\n[methods.raw]\n")).unwrap_err().to_string();
        assert!(e.contains("line 5") && e.contains("recall_k"), "{e}");
        let e = parse(&format!("{BASE}positive_radius_m = 12.0\n[methods.raw]\n")).unwrap_err().to_string();
        assert!(e.contains("line 5") && e.contains("radii"), "{e}");
        let e = parse(&format!("{BASE}[methods.raw.variants.default]\nheight = 2\n")).unwrap_err().to_string();
        assert!(e.contains("base variant"), "{e}");
        let e = parse(BASE).unwrap_err().to_string();
        assert!(e.contains("no methods"), "{e}");
        // A dot in a variant's name splits the TOML key: say so, and how to write it.
        let e = parse(&format!("{BASE}[methods.raw.variants.h-0.5]\nheight = 4\n")).unwrap_err().to_string();
        assert!(e.contains("variant `h-0`") && e.contains("`h-0.5` was read as variant"), "{e}");
        assert!(e.contains(r#"[methods.raw.variants."h-0.5"]"#), "{e}");
        let quoted = parse(&format!("{BASE}[methods.raw.variants.\"h-0.5\"]\nheight = 4\n")).unwrap();
        assert_eq!(quoted.methods[1].variant, "h-0.5");
    }

    #[test]
    fn the_resolved_protocol_round_trips_through_toml() {
        let p = parse(&format!("{BASE}seeds = [4, 5]\n[methods.row-fft]\n[methods.raw.variants.small]\nheight = 4\n"))
            .unwrap();
        let back: Protocol = toml::from_str(&p.to_toml()).unwrap();
        assert_eq!(back, p);
        assert_eq!(back.hash(), p.hash());
    }

    #[test]
    fn methods_not_run_carry_their_reason_and_are_checked() {
        let p = parse(&format!("{BASE}not_run = {{ scan-context = \"LiDAR only\" }}\n[methods.raw]\n")).unwrap();
        assert_eq!(p.not_run.get("scan-context").map(String::as_str), Some("LiDAR only"));
        assert!(p.to_toml().contains("not_run"));
        let back: Protocol = toml::from_str(&p.to_toml()).unwrap();
        assert_eq!(back, p);
        let plain = parse(&format!("{BASE}[methods.raw]\n")).unwrap();
        assert!(!plain.to_toml().contains("not_run"), "left out when empty: older run hashes stay valid");
        for (entry, want) in [
            ("no-such = \"x\"", "not a method of this build"),
            ("raw = \"x\"", "which [methods.raw] runs"),
            ("bow = \" \"", "say why `bow`"),
        ] {
            let e = parse(&format!("{BASE}not_run = {{ {entry} }}\n[methods.raw]\n")).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("line 5"), "{e}");
        }
    }

    #[test]
    fn narrowing_keeps_only_what_is_asked() {
        let mut p = parse(&format!("{BASE}seeds = [1, 2, 3]\n[methods.raw]\n[methods.row-fft]\n")).unwrap();
        p.narrow(Some(&["row-fft".to_string()]), Some(&[2]), Path::new("x")).unwrap();
        assert_eq!(p.methods.len(), 1);
        assert_eq!(p.seeds, vec![2]);
        assert!(p.narrow(Some(&["bow".to_string()]), None, Path::new("x")).is_err());
    }
}
