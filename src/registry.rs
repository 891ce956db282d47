//! The method registry: name → constructor from the method's TOML section.
//!
//! Each method has a parameter struct (serde, unknown keys refused against its `DOCS`, documented defaults,
//! a `check()` run before any training, as linfa's `ParamGuard`). Registering a method is
//! one line in [`Registry::builtin`] (or `Registry::builtin().with::<M>()` from outside).
use crate::data::FrameShape;
use crate::error::{Error, Result};
use crate::learner::Learner;
use crate::method::{BuildCtx, CostPrior, MemoryPrior, Method, MethodParams};
use serde::Serialize;

/// A documented parameter with its default value (TOML syntax).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamDoc {
    pub name: String,
    pub default: String,
    pub doc: String,
}

/// A registry entry: name, docs and type-erased constructors.
#[derive(Clone)]
pub struct MethodSpec {
    pub name: &'static str,
    pub summary: &'static str,
    /// [`Method::SEED_INDEPENDENT`].
    pub seed_independent: bool,
    docs: fn() -> Vec<ParamDoc>,
    resolve: fn(&toml::Table) -> std::result::Result<toml::Table, String>,
    build: fn(&toml::Table, &BuildCtx) -> Result<Box<dyn Learner>>,
    cost: fn(&toml::Table) -> CostPrior,
    memory: fn(&toml::Table, FrameShape) -> Option<MemoryPrior>,
}

/// Rewrites every float that is an f32 widened to f64 (0.8999999761581421) as the shortest
/// decimal of that f32 (0.9), recursively: what `bench methods` and `run.toml` show. The
/// f32 parsed back from it is the same value, so runs do not change.
fn tidy_floats(v: &mut toml::Value) {
    match v {
        toml::Value::Float(f) if (*f as f32) as f64 == *f && f.is_finite() => {
            if let Ok(short) = format!("{}", *f as f32).parse::<f64>() {
                *f = short;
            }
        }
        toml::Value::Array(a) => a.iter_mut().for_each(tidy_floats),
        toml::Value::Table(t) => t.iter_mut().for_each(|(_, v)| tidy_floats(v)),
        _ => {}
    }
}

fn to_table<P: Serialize>(p: &P) -> std::result::Result<toml::Table, String> {
    let mut v = toml::Value::Table(toml::Table::try_from(p).map_err(|e| e.to_string())?);
    tidy_floats(&mut v);
    match v {
        toml::Value::Table(t) => Ok(t),
        _ => unreachable!("a table stays a table"),
    }
}

fn parse_params<P: MethodParams>(table: &toml::Table) -> std::result::Result<P, String> {
    // Unknown keys are refused here, from the documented names, so that parameter structs
    // can share fields through `#[serde(flatten)]` (which `deny_unknown_fields` forbids).
    if let Some(k) = table.keys().find(|k| !P::DOCS.iter().any(|(name, _)| name == k)) {
        let known: Vec<String> = P::DOCS.iter().map(|(name, _)| format!("`{name}`")).collect();
        return Err(format!("unknown field `{k}`, expected one of {}", known.join(", ")));
    }
    // The given keys over the method's own defaults: a parameter struct that flattens a
    // shared one (`#[serde(flatten)]`) with other defaults (netvlad's `context_convs = 3`
    // over GplParams' 0) would otherwise take the shared struct's defaults for every key
    // not given, since serde fills a flattened field from its own `Default`.
    let mut full = to_table(&P::default())?;
    for (k, v) in table {
        full.insert(k.clone(), v.clone());
    }
    let p: P = full.try_into().map_err(|e: toml::de::Error| e.message().to_string())?;
    p.check()?;
    Ok(p)
}

impl MethodSpec {
    /// The entry of method `M`.
    pub fn of<M: Method>() -> Self {
        MethodSpec {
            name: M::NAME,
            summary: M::SUMMARY,
            seed_independent: M::SEED_INDEPENDENT,
            docs: || {
                let defaults = to_table(&M::Params::default()).unwrap_or_default();
                M::Params::DOCS
                    .iter()
                    .map(|(name, doc)| ParamDoc {
                        name: name.to_string(),
                        default: defaults.get(*name).map(|v| v.to_string()).unwrap_or_else(|| "(none)".into()),
                        doc: doc.to_string(),
                    })
                    .collect()
            },
            resolve: |t| {
                let p: M::Params = parse_params(t)?;
                to_table(&p)
            },
            build: |t, ctx| {
                let p: M::Params =
                    parse_params(t).map_err(|message| Error::Method { method: M::NAME.into(), message })?;
                Ok(Box::new(M::build(p, ctx)?))
            },
            cost: |t| parse_params::<M::Params>(t).map(|p| M::cost_prior(&p)).unwrap_or_default(),
            memory: |t, shape| parse_params::<M::Params>(t).ok().map(|p| M::memory_prior(&p, shape)),
        }
    }

    /// [`Method::memory_prior`] for these parameters and frames (None when they do not
    /// parse).
    pub fn memory_prior(&self, params: &toml::Table, shape: FrameShape) -> Option<MemoryPrior> {
        (self.memory)(params, shape)
    }

    /// [`Method::cost_prior`] for these parameters (the default prior when they do not parse).
    pub fn cost_prior(&self, params: &toml::Table) -> CostPrior {
        (self.cost)(params)
    }

    /// Documented parameters with defaults.
    pub fn params(&self) -> Vec<ParamDoc> {
        (self.docs)()
    }

    /// Checks parameters and fills in defaults (the resolved section written to `run.toml`).
    pub fn resolve(&self, params: &toml::Table) -> std::result::Result<toml::Table, String> {
        (self.resolve)(params)
    }

    /// Builds a learner.
    pub fn build(&self, params: &toml::Table, ctx: &BuildCtx) -> Result<Box<dyn Learner>> {
        (self.build)(params, ctx)
    }
}

/// The set of methods a run can use.
#[derive(Clone)]
pub struct Registry {
    specs: Vec<MethodSpec>,
}

impl Registry {
    /// Every method shipped with the harness.
    pub fn builtin() -> Self {
        use crate::baselines;
        Registry {
            specs: vec![
                MethodSpec::of::<baselines::raw::Raw>(),
                MethodSpec::of::<baselines::row_fft::RowFft>(),
                MethodSpec::of::<baselines::sh_spectrum::ShSpectrum>(),
                MethodSpec::of::<baselines::scan_context::ScanContext>(),
                MethodSpec::of::<baselines::cohog::Cohog>(),
                MethodSpec::of::<baselines::bow::Bow>(),
                MethodSpec::of::<baselines::learned::NetVladMethod>(),
                MethodSpec::of::<baselines::regionvlad::RegionVlad>(),
                MethodSpec::of::<baselines::learned::Finetune>(),
                MethodSpec::of::<baselines::learned::Joint>(),
                MethodSpec::of::<crate::bioslam::learner::Bioslam>(),
                MethodSpec::of::<baselines::learned::SiMethod>(),
                MethodSpec::of::<baselines::learned::EwcMethod>(),
                MethodSpec::of::<baselines::gr::GenerativeReplay>(),
                MethodSpec::of::<baselines::learned::ExperienceReplay>(),
                MethodSpec::of::<crate::external::External>(),
            ],
        }
    }

    /// Adds (or replaces) method `M`.
    pub fn with<M: Method>(mut self) -> Self {
        self.specs.retain(|s| s.name != M::NAME);
        self.specs.push(MethodSpec::of::<M>());
        self
    }

    /// The entry named `name`.
    pub fn get(&self, name: &str) -> Option<&MethodSpec> {
        self.specs.iter().find(|s| s.name == name)
    }

    /// The entry named `name`, or an error listing the known names.
    pub fn require(&self, name: &str) -> Result<&MethodSpec> {
        self.get(name).ok_or_else(|| Error::Method {
            method: name.to_string(),
            message: format!("unknown method; known methods: {} (see `bench methods`)", self.names().join(", ")),
        })
    }

    /// Names of all entries, in registration order.
    pub fn names(&self) -> Vec<&'static str> {
        self.specs.iter().map(|s| s.name).collect()
    }

    /// All entries.
    pub fn specs(&self) -> &[MethodSpec] {
        &self.specs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The tidied decimal parses back to the very same f32, nested values included.
        #[test]
        fn tidy_floats_keeps_every_f32(x in proptest::num::f32::NORMAL | proptest::num::f32::SUBNORMAL | proptest::num::f32::ZERO) {
            let mut v = toml::Value::Array(vec![toml::Value::Float(x as f64)]);
            tidy_floats(&mut v);
            let toml::Value::Array(a) = &v else { unreachable!() };
            let toml::Value::Float(f) = a[0] else { unreachable!() };
            prop_assert_eq!(f as f32, x);
            let (short, wide) = (f.to_string().len(), (x as f64).to_string().len());
            prop_assert!(short <= wide);
        }
    }

    /// A method whose flattened shared parameters have other defaults than the shared
    /// struct's keeps its own for every key not given (netvlad's and regionvlad's
    /// `context_convs = 3`; the shared GplParams' is 0), with or without other keys.
    #[test]
    fn flattened_parameters_keep_the_methods_own_defaults() {
        let reg = Registry::builtin();
        for name in ["netvlad", "regionvlad"] {
            let spec = reg.get(name).unwrap();
            for body in ["", "lr = 1e-4", "lr = 1e-4\nbatch = 8"] {
                let t: toml::Table = toml::from_str(body).unwrap();
                let r = spec.resolve(&t).unwrap();
                assert_eq!(r["context_convs"].as_integer(), Some(3), "{name} `{body}`: {r:?}");
                let lr = if body.contains("lr") { 1e-4 } else { 3e-4 };
                assert!((r["lr"].as_float().unwrap() - lr).abs() < 1e-9, "{name} `{body}`: {r:?}");
            }
            let t: toml::Table = toml::from_str("context_convs = 0").unwrap();
            assert_eq!(spec.resolve(&t).unwrap()["context_convs"].as_integer(), Some(0), "{name}: a given key wins");
        }
        // finetune's shared default stays 0.
        let t: toml::Table = toml::from_str("lr = 3e-4").unwrap();
        assert_eq!(reg.get("finetune").unwrap().resolve(&t).unwrap()["context_convs"].as_integer(), Some(0));
    }

    /// Each learned method's defaults are the values the tuning procedure chose
    /// (docs/experiments/tuning.md), whatever the shared struct's default is.
    #[test]
    fn learned_methods_default_to_their_tuned_values() {
        let reg = Registry::builtin();
        let resolved = |name: &str| reg.get(name).unwrap().resolve(&toml::Table::new()).unwrap();
        let float = |name: &str, key: &str| resolved(name)[key].as_float().unwrap();
        for (name, lr) in [
            ("finetune", 3e-4),
            ("netvlad", 3e-4),
            ("regionvlad", 3e-4),
            ("si", 3e-4),
            ("ewc", 1e-3),
            ("gr", 3e-4),
            ("er", 1e-3),
            ("joint", 1e-3),
            ("bioslam", 1e-3),
        ] {
            assert!((float(name, "lr") - lr).abs() < 1e-9, "{name}: lr {}", float(name, "lr"));
        }
        assert_eq!(float("si", "c"), 1.0);
        assert_eq!(float("ewc", "lambda"), 5000.0);
        assert_eq!(float("gr", "w_distill"), 9.0);
    }

    #[test]
    fn tidy_floats_shortens_widened_f32_only() {
        let mut v = toml::Value::Float(0.9f32 as f64);
        tidy_floats(&mut v);
        assert_eq!(v.as_float(), Some(0.9));
        // A genuine f64 that is not an f32 stays as it is.
        let mut w = toml::Value::Float(0.1);
        tidy_floats(&mut w);
        assert_eq!(w.as_float(), Some(0.1));
    }
}
