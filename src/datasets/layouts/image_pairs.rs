//! The `image-pairs` layout (docs/real-data.md).
use super::*;

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct PairsConfig {
    /// Domain name when `root` holds one layout.
    domain: String,
    /// Several domains: each is a sub-folder of `root` with its own ref/, query/, gt.csv.
    domains: Vec<String>,
    /// Share of the references (in file order) in the train trajectory; the rest are test.
    train_fraction: f64,
    /// Metres between consecutive references (positions for training-tuple mining).
    ref_spacing_m: f64,
    /// Use the images' own size when they all share one (training-free methods at full size).
    native_size: bool,
}

impl Default for PairsConfig {
    fn default() -> Self {
        PairsConfig {
            domain: "pairs".into(),
            domains: vec![],
            train_fraction: 0.5,
            ref_spacing_m: 1.0,
            native_size: false,
        }
    }
}

const IMAGE_EXTS: &[&str] = &["png", "jpg", "jpeg"];

/// `image-pairs`: `<root>/ref/*`, `<root>/query/*`, `<root>/gt.csv` (`query,refs`, refs
/// separated by `;`). References get positions `ref_spacing_m` apart in file order; a query
/// sits at its first match; evaluation positives are gt.csv's, exactly.
pub fn image_pairs(common: &mut Common, rest: toml::Table, problems: &mut Vec<String>) -> R<Layout> {
    let cfg: PairsConfig = own(rest)?;
    if !(cfg.train_fraction > 0.0 && cfg.train_fraction < 1.0) {
        return Err("train_fraction must be in (0, 1)".into());
    }
    let domains: Vec<(String, PathBuf)> = if cfg.domains.is_empty() {
        vec![(cfg.domain.clone(), common.root.clone())]
    } else {
        cfg.domains.iter().map(|d| (d.clone(), common.root.join(d))).collect()
    };
    let mut out = Vec::new();
    let mut sizes = HashSet::new();
    for (domain, dir) in &domains {
        for sub in ["ref", "query"] {
            if !dir.join(sub).is_dir() {
                return Err(format!("{} is missing (layout: ref/, query/, gt.csv)", dir.join(sub).display()));
            }
        }
        let refs = list_files(&dir.join("ref"), IMAGE_EXTS)?;
        let queries = list_files(&dir.join("query"), IMAGE_EXTS)?;
        if refs.is_empty() {
            return Err(format!("{}: no .png/.jpg images", dir.join("ref").display()));
        }
        let gt_path = dir.join("gt.csv");
        let gt_text = text(&gt_path)?;
        let ref_names: Vec<String> = refs.iter().map(|p| name_of(p)).collect();
        let ref_index: BTreeMap<&str, usize> = ref_names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
        let query_names: HashSet<String> = queries.iter().map(|p| name_of(p)).collect();
        let mut gt: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for (i, line) in gt_text.lines().enumerate() {
            let l = line.trim();
            if l.is_empty() || (i == 0 && l.to_ascii_lowercase().starts_with("query")) {
                continue;
            }
            let (q, rs) = l
                .split_once(',')
                .ok_or_else(|| format!("{}: line {}: expected `query,refs`", gt_path.display(), i + 1))?;
            let q = q.trim().to_string();
            let mut bad = Vec::new();
            if !query_names.contains(&q) {
                bad.push(format!("query `{q}` is not in query/"));
            }
            let mut matches = Vec::new();
            for r in rs.split(';').map(str::trim).filter(|r| !r.is_empty()) {
                if ref_index.contains_key(r) {
                    matches.push(r.to_string());
                } else {
                    bad.push(format!("reference `{r}` is not in ref/"));
                }
            }
            if !bad.is_empty() {
                let msg = format!("{}: line {}: {}", gt_path.display(), i + 1, bad.join("; "));
                if !common.skip_bad {
                    return Err(format!("{msg} (set `skip_bad = true` to leave such entries out)"));
                }
                problems.push(format!("skipped: {msg}"));
                if !query_names.contains(&q) {
                    continue;
                }
            }
            gt.insert(q, matches);
        }
        let cut = ((cfg.train_fraction * refs.len() as f64).round() as usize).clamp(1, refs.len().max(2) - 1);
        let split_of = |i: usize| if i < cut { Split::Train } else { Split::Test };
        let traj = |s: Split| format!("{domain}-{}", if s == Split::Train { "train" } else { "test" });
        for (i, p) in refs.iter().enumerate() {
            let s = split_of(i);
            let mut c = cand(domain, &traj(s), s, 0, VisitRole::Reference, Source::Image { path: p.clone() });
            c.position = [i as f64 * cfg.ref_spacing_m, 0.0, 0.0];
            c.timestamp = i as f64;
            c.key = format!("ref/{}", ref_names[i]);
            out.push(c);
        }
        for (k, p) in queries.iter().enumerate() {
            let n = name_of(p);
            let matches = gt.get(&n).cloned().unwrap_or_default();
            if matches.is_empty() {
                problems.push(format!("{}: no reference matches (not in gt.csv, or none listed)", p.display()));
            }
            let first = matches.first().and_then(|m| ref_index.get(m.as_str()).copied());
            let i = first.unwrap_or(refs.len() - 1);
            let s = split_of(i);
            let mut c = cand(domain, &traj(s), s, 1, VisitRole::Query, Source::Image { path: p.clone() });
            c.position = [i as f64 * cfg.ref_spacing_m, 0.0, 0.0];
            c.timestamp = k as f64;
            c.key = format!("query/{n}");
            c.matches = matches.iter().map(|m| format!("ref/{m}")).collect();
            out.push(c);
        }
        if cfg.native_size {
            for p in refs.iter().chain(&queries) {
                if let Ok((w, h)) = image::image_dimensions(p) {
                    sizes.insert((h as usize, w as usize));
                }
            }
        }
    }
    if cfg.native_size {
        if sizes.len() == 1 {
            let (h, w) = sizes.into_iter().next().unwrap_or((common.height, common.width));
            common.height = h;
            common.width = w;
        } else {
            problems.push(format!(
                "native_size: the images have {} different sizes; frames resampled to {}×{}",
                sizes.len(),
                common.height,
                common.width
            ));
        }
    }
    // Train trajectory first, then test, per domain (ids follow this order).
    out.sort_by_key(|c| (domains.iter().position(|d| d.0 == c.domain), c.split == Split::Test, c.visit));
    Ok(Layout {
        candidates: out,
        domains: domains.iter().map(|(d, _)| (d.clone(), "rgb".to_string())).collect(),
        maps: vec![],
        problems: std::mem::take(problems),
        table_positives: true,
    })
}
