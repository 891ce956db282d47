//! The `nordland` layout (docs/real-data.md): one folder per season holding the same place
//! sequence along the Nordland railway, the same file name being the same place in every
//! season (the published Nordland footage, and its trimmed 64 × 32 copies).
//!
//! The route becomes a stream of areas, as the paper's City is: `sections` consecutive
//! pieces of the route are the domains, streamed in route order, and the season change is
//! the appearance gap inside each. Each section is cut into `blocks_per_section` runs of
//! consecutive places; each run is one trajectory with two visits, the `reference` season
//! (visit 0) and the `query` season (visit 1). Every `test_every`-th run is held out for
//! test, the others train (a stream segment each). `guard` places are dropped at both ends
//! of every run, so that kept places of two runs are at least `2·guard + 1` places apart:
//! with the protocol's positive radius below `guard + 1` places no test place is a
//! positive of a train place. Positions are `place_spacing_m` apart along a line (the
//! trimmed copy has no GPS; with the default 1.0 the protocol's radii count places).
//! Places whose frames are darker than `dark_threshold` (mean grey level, 0–1) in every
//! season are tunnels and are dropped (0 keeps them).
use super::*;

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct NordlandConfig {
    /// Season folder of the reference frames (visit 0).
    reference: String,
    /// Season folder of the query frames (visit 1).
    query: String,
    /// Domains: consecutive sections of the route, streamed in route order.
    sections: usize,
    /// Names of the sections (default `section1`, `section2`, …).
    domains: Vec<String>,
    /// Runs of consecutive places per section (one trajectory each).
    blocks_per_section: usize,
    /// Every `test_every`-th run of a section is test (0: none).
    test_every: usize,
    /// Places dropped at both ends of every run.
    guard: usize,
    /// Mean grey level (0–1) below which a place dark in every season is dropped; 0 keeps all.
    dark_threshold: f64,
    /// Distance between consecutive places along the route.
    place_spacing_m: f64,
    /// Only the first `max_places` places of the route (0: all), for quick looks.
    max_places: usize,
}

impl Default for NordlandConfig {
    fn default() -> Self {
        NordlandConfig {
            reference: "summer".into(),
            query: "winter".into(),
            sections: 4,
            domains: vec![],
            blocks_per_section: 6,
            test_every: 3,
            guard: 3,
            dark_threshold: 0.1,
            place_spacing_m: 1.0,
            max_places: 0,
        }
    }
}

const IMAGE_EXTS: &[&str] = &["png", "jpg", "jpeg"];

/// Mean grey level (0–1) of an image file.
fn mean_grey(path: &Path) -> R<f64> {
    let bytes = formats::read_file(path).map_err(|e| e.to_string())?;
    let img = image::load_from_memory(&bytes).map_err(|e| format!("{}: not a readable image ({e})", path.display()))?;
    let g = img.to_luma8();
    let n = (g.width() as usize * g.height() as usize).max(1);
    Ok(g.pixels().map(|p| p.0[0] as f64).sum::<f64>() / n as f64 / 255.0)
}

/// `nordland`: `<root>/<reference>/*.png|jpg` and `<root>/<query>/*.png|jpg`, one file per
/// place in route order (file-name order), the same name in both folders.
pub fn nordland(common: &Common, rest: toml::Table, problems: &mut Vec<String>) -> R<Layout> {
    let cfg: NordlandConfig = own(rest)?;
    if cfg.reference == cfg.query {
        return Err(format!("reference and query are both `{}`: name two season folders", cfg.reference));
    }
    if cfg.sections == 0 || cfg.blocks_per_section == 0 {
        return Err("sections and blocks_per_section must be at least 1".into());
    }
    if !cfg.domains.is_empty() && cfg.domains.len() != cfg.sections {
        return Err(format!("domains names {} sections, sections = {}", cfg.domains.len(), cfg.sections));
    }
    if cfg.test_every == 1 {
        return Err("test_every = 1 makes every run a test run: use 0 (no test) or at least 2".into());
    }
    if !(cfg.dark_threshold >= 0.0 && cfg.dark_threshold < 1.0) {
        return Err(format!("dark_threshold must be in [0, 1) (got {})", cfg.dark_threshold));
    }
    if !(cfg.place_spacing_m > 0.0 && cfg.place_spacing_m.is_finite()) {
        return Err(format!("place_spacing_m must be a positive number (got {})", cfg.place_spacing_m));
    }
    let seasons = [cfg.reference.as_str(), cfg.query.as_str()];
    let mut files: Vec<BTreeMap<String, PathBuf>> = Vec::new();
    for s in seasons {
        let dir = common.root.join(s);
        if !dir.is_dir() {
            return Err(format!("{} is missing (layout: one folder per season, <root>/{s}/*.png)", dir.display()));
        }
        let listed = list_files(&dir, IMAGE_EXTS)?;
        if listed.is_empty() {
            return Err(format!("{}: no .png/.jpg images", dir.display()));
        }
        files.push(listed.into_iter().map(|p| (name_of(&p), p)).collect());
    }
    // Places: the names in both seasons, in name order (route order).
    let mut names: Vec<String> = Vec::new();
    for (k, s) in seasons.iter().enumerate() {
        let other = &files[1 - k];
        let missing: Vec<&String> = files[k].keys().filter(|n| !other.contains_key(*n)).collect();
        if !missing.is_empty() {
            let msg = format!(
                "{} file(s) of {}/ have no file of the same name in {}/ (first: {})",
                missing.len(),
                common.root.join(s).display(),
                seasons[1 - k],
                missing[0]
            );
            if !common.skip_bad {
                return Err(format!("{msg}; the same name must be the same place in both seasons (set `skip_bad = true` to leave them out)"));
            }
            problems.push(format!("skipped: {msg}"));
        }
    }
    names.extend(files[0].keys().filter(|n| files[1].contains_key(*n)).cloned());
    if cfg.max_places > 0 {
        names.truncate(cfg.max_places);
    }
    let n = names.len();
    let runs = cfg.sections * cfg.blocks_per_section;
    if n < runs * (2 * cfg.guard + 1) {
        return Err(format!(
            "{n} places cannot make {} sections × {} runs with {} guard places at each end",
            cfg.sections, cfg.blocks_per_section, cfg.guard
        ));
    }
    let domain_names: Vec<String> = if cfg.domains.is_empty() {
        (1..=cfg.sections).map(|k| format!("section{k}")).collect()
    } else {
        cfg.domains.clone()
    };
    let mut out = Vec::new();
    let mut dark = 0usize;
    for (k, domain) in domain_names.iter().enumerate() {
        let (s0, s1) = (k * n / cfg.sections, (k + 1) * n / cfg.sections);
        let len = s1 - s0;
        for b in 0..cfg.blocks_per_section {
            let (b0, b1) = (s0 + b * len / cfg.blocks_per_section, s0 + (b + 1) * len / cfg.blocks_per_section);
            let test = cfg.test_every > 0 && (b + 1) % cfg.test_every == 0;
            let split = if test { Split::Test } else { Split::Train };
            let trajectory = format!("{domain}-run{}", b + 1);
            let run = k * cfg.blocks_per_section + b;
            for i in (b0 + cfg.guard)..b1.saturating_sub(cfg.guard) {
                let paths = [&files[0][&names[i]], &files[1][&names[i]]];
                if cfg.dark_threshold > 0.0 {
                    let (mut all_dark, mut bad) = (true, false);
                    for p in paths {
                        match mean_grey(p) {
                            Ok(m) => all_dark &= m < cfg.dark_threshold,
                            Err(e) if common.skip_bad => {
                                problems.push(format!("skipped: {e}"));
                                bad = true;
                            }
                            Err(e) => return Err(format!("{e} (set `skip_bad = true` to leave such files out)")),
                        }
                    }
                    if bad {
                        continue;
                    }
                    if all_dark {
                        dark += 1;
                        continue;
                    }
                }
                for (visit, path) in paths.into_iter().enumerate() {
                    let role = if visit == 0 { VisitRole::Reference } else { VisitRole::Query };
                    let mut c =
                        cand(domain, &trajectory, split, visit as u32, role, Source::Image { path: path.clone() });
                    c.position = [i as f64 * cfg.place_spacing_m, 0.0, 0.0];
                    c.timestamp = i as f64;
                    out.push((run, c));
                }
            }
        }
    }
    if dark > 0 {
        problems.push(format!(
            "{dark} of {n} places dropped as tunnels (darker than {} in both seasons)",
            cfg.dark_threshold
        ));
    }
    // Per domain: train runs first, then test, in route order; a run's reference visit
    // before its query visit (ids follow this order).
    out.sort_by_key(|(run, c)| (run / cfg.blocks_per_section, c.split == Split::Test, *run, c.visit));
    Ok(Layout {
        candidates: out.into_iter().map(|(_, c)| c).collect(),
        domains: domain_names.iter().map(|d| (d.clone(), "rgb".to_string())).collect(),
        maps: vec![],
        problems: std::mem::take(problems),
        table_positives: false,
    })
}
