//! The architecture as `ARCHITECTURE.md` states it, checked against the code of the root
//! crate (`src/`): no import cycle between its files, no module depending on what its
//! code-map row says it must not depend on, and only the registry naming the baselines.
//! (The crates below the root, `crates/nn`, `crates/core`, `baselines/` and `bioslam/`,
//! cannot reach up: the compiler enforces their arrows.)
//!
//! References are read from the source text: every `crate::a::b` path (and every item of
//! a `crate::{a, b::c}` group), every `super::` path resolved against the file's module,
//! with comments and `#[cfg(test)]` modules left out (tests may reach anywhere). A path is
//! attributed to the deepest file module it names.
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every `.rs` file under `dir`, sorted.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The module path of a file of `src/` (`src/a/b.rs` and `src/a/b/mod.rs` → `a::b`;
/// `lib.rs` → the crate root, ""); `None` for the binary's files.
fn module_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).unwrap();
    let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    let last = parts.pop().unwrap();
    if parts.is_empty() && (last == "main.rs" || last == "lib.rs") {
        return (last == "lib.rs").then(String::new);
    }
    if parts.first().is_some_and(|p| p == "bin") {
        return None;
    }
    if last != "mod.rs" {
        parts.push(last.trim_end_matches(".rs").to_string());
    }
    Some(parts.join("::"))
}

/// The code without comments, string literals and `#[cfg(test)]` items.
fn code_of(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let b = text.as_bytes();
    let mut i = 0;
    while i < b.len() {
        if b[i..].starts_with(b"//") {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i..].starts_with(b"/*") {
            i = text[i..].find("*/").map_or(b.len(), |j| i + j + 2);
        } else if b[i..].starts_with(b"r#\"") {
            i = text[i + 3..].find("\"#").map_or(b.len(), |j| i + 3 + j + 2);
        } else if b[i] == b'\'' {
            // A char literal ('x', '\n', '≥') is skipped; a lifetime ('a) is kept.
            let next = text[i + 1..].chars().next().unwrap_or(' ');
            let after = i + 1 + next.len_utf8();
            if next == '\\' {
                i = text[i + 2..].find('\'').map_or(b.len(), |j| i + 2 + j + 1);
            } else if b.get(after) == Some(&b'\'') {
                i = after + 1;
            } else {
                out.push('\'');
                i += 1;
            }
        } else if b[i] == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
        } else if b[i..].starts_with(b"#[cfg(test)]") {
            // Skip the attribute and the item it guards (up to its matching brace or `;`).
            i += "#[cfg(test)]".len();
            let mut depth = 0usize;
            while i < b.len() {
                match b[i] {
                    b'{' => depth += 1,
                    b'}' => {
                        depth -= 1;
                        if depth == 0 {
                            i += 1;
                            break;
                        }
                    }
                    b';' if depth == 0 => {
                        i += 1;
                        break;
                    }
                    _ => {}
                }
                i += 1;
            }
        } else {
            let ch = text[i..].chars().next().unwrap();
            out.push(ch);
            i += ch.len_utf8();
        }
    }
    out
}

fn ident_at(s: &str) -> (&str, &str) {
    let end = s.find(|c: char| !(c.is_alphanumeric() || c == '_')).unwrap_or(s.len());
    (&s[..end], &s[end..])
}

/// The paths (`a::b::c`, without the `crate::` prefix) that `rest` (the text right after a
/// `crate::` or resolved `super::`) names: one path, or one per item of a `{...}` group.
fn paths_after(rest: &str, prefix: &[String]) -> Vec<Vec<String>> {
    let rest = rest.trim_start();
    if let Some(group) = rest.strip_prefix('{') {
        let mut depth = 0usize;
        let mut items = Vec::new();
        let mut start = 0;
        for (k, c) in group.char_indices() {
            match c {
                '{' => depth += 1,
                '}' if depth == 0 => {
                    items.push(&group[start..k]);
                    break;
                }
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    items.push(&group[start..k]);
                    start = k + 1;
                }
                _ => {}
            }
        }
        return items.into_iter().flat_map(|it| paths_after(it, prefix)).collect();
    }
    let mut path = prefix.to_vec();
    let mut s = rest;
    loop {
        let (id, tail) = ident_at(s);
        if id.is_empty() {
            break;
        }
        path.push(id.to_string());
        match tail.strip_prefix("::") {
            Some(t) if t.trim_start().starts_with('{') => {
                return paths_after(t, &path);
            }
            Some(t) => s = t,
            None => break,
        }
    }
    vec![path]
}

/// For each file module of the crate whose sources are in `dir` (relative to the
/// repository), the file modules of that crate its code references.
fn file_graph_of(dir: &str) -> (BTreeMap<String, BTreeSet<String>>, BTreeMap<String, String>) {
    let src = root().join(dir);
    let mut texts = BTreeMap::new();
    for f in rust_files(&src) {
        if let Some(m) = module_of(&src, &f) {
            texts.insert(m, code_of(&std::fs::read_to_string(&f).unwrap()));
        }
    }
    let modules: BTreeSet<String> = texts.keys().cloned().collect();
    let mut graph = BTreeMap::new();
    for (m, code) in &texts {
        let here: Vec<String> = if m.is_empty() { vec![] } else { m.split("::").map(String::from).collect() };
        let mut refs = BTreeSet::new();
        let mut add = |path: Vec<String>| {
            // The deepest file module the path names.
            for n in (1..=path.len()).rev() {
                let cand = path[..n].join("::");
                if modules.contains(&cand) {
                    if &cand != m {
                        refs.insert(cand);
                    }
                    return;
                }
            }
        };
        for (k, _) in code.match_indices("crate::") {
            let before = code[..k].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '$') {
                continue;
            }
            for p in paths_after(&code[k + "crate::".len()..], &[]) {
                add(p);
            }
        }
        for (k, _) in code.match_indices("super::") {
            let before = code[..k].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            // `super::super::x`: count the levels.
            let mut rest = &code[k..];
            let mut up = 0;
            while let Some(r) = rest.strip_prefix("super::") {
                up += 1;
                rest = r;
            }
            if up > here.len() {
                continue;
            }
            let base = here[..here.len() - up].to_vec();
            for p in paths_after(rest, &base) {
                add(p);
            }
        }
        graph.insert(m.clone(), refs);
    }
    (graph, texts)
}

/// The graph of the root crate (`src/`).
fn file_graph() -> (BTreeMap<String, BTreeSet<String>>, BTreeMap<String, String>) {
    file_graph_of("src")
}

fn is_within(a: &str, b: &str) -> bool {
    b.is_empty() || a == b || a.starts_with(&format!("{b}::"))
}

/// Cycles of the file graph, ignoring the edges between a module and its own submodules
/// (a `mod.rs` and the files it declares share one idea by construction).
fn cycles(graph: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    let edges = |m: &String| -> Vec<String> {
        graph[m].iter().filter(|t| !is_within(t, m) && !is_within(m, t)).cloned().collect()
    };
    // Tarjan's strongly connected components.
    struct St<'a> {
        index: BTreeMap<&'a String, usize>,
        low: BTreeMap<&'a String, usize>,
        on: BTreeSet<&'a String>,
        stack: Vec<&'a String>,
        out: Vec<Vec<String>>,
    }
    fn visit<'a>(
        v: &'a String,
        graph: &'a BTreeMap<String, BTreeSet<String>>,
        edges: &dyn Fn(&String) -> Vec<String>,
        st: &mut St<'a>,
    ) {
        let n = st.index.len();
        st.index.insert(v, n);
        st.low.insert(v, n);
        st.stack.push(v);
        st.on.insert(v);
        for w in edges(v) {
            let w = graph.get_key_value(&w).unwrap().0;
            if !st.index.contains_key(w) {
                visit(w, graph, edges, st);
                let l = st.low[w].min(st.low[v]);
                st.low.insert(v, l);
            } else if st.on.contains(w) {
                let l = st.index[w].min(st.low[v]);
                st.low.insert(v, l);
            }
        }
        if st.low[v] == st.index[v] {
            let mut comp = Vec::new();
            loop {
                let w = st.stack.pop().unwrap();
                st.on.remove(w);
                comp.push(w.clone());
                if w == v {
                    break;
                }
            }
            if comp.len() > 1 {
                comp.sort();
                st.out.push(comp);
            }
        }
    }
    let mut st = St { index: BTreeMap::new(), low: BTreeMap::new(), on: BTreeSet::new(), stack: vec![], out: vec![] };
    for v in graph.keys() {
        if !st.index.contains_key(v) {
            visit(v, graph, &edges, &mut st);
        }
    }
    st.out
}

#[test]
fn the_reference_reader_resolves_groups_super_and_skips_comments_and_tests() {
    let code = code_of(
        "use crate::{a::B, c::{d::E, F}};\n// crate::commented\nuse super::g::H;\n\"crate::in_string\"\n#[cfg(test)]\nmod tests { use crate::tested; }\n",
    );
    assert!(!code.contains("commented") && !code.contains("in_string") && !code.contains("tested"), "{code}");
    let k = code.find("crate::").unwrap();
    let paths = paths_after(&code[k + 7..], &[]);
    let flat: Vec<String> = paths.iter().map(|p| p.join("::")).collect();
    assert_eq!(flat, ["a::B", "c::d::E", "c::F"]);
    let g: BTreeMap<String, BTreeSet<String>> = [
        ("a".to_string(), BTreeSet::from(["b".to_string()])),
        ("b".to_string(), BTreeSet::from(["a".to_string()])),
        ("c".to_string(), BTreeSet::from(["c::d".to_string()])),
        ("c::d".to_string(), BTreeSet::from(["c".to_string()])),
    ]
    .into();
    // a ↔ b is a cycle; a module and its own submodule are not.
    assert_eq!(cycles(&g), vec![vec!["a".to_string(), "b".to_string()]]);
}

#[test]
fn no_crate_of_the_workspace_has_an_import_cycle() {
    for (dir, at_least) in
        [("src", 36), ("baselines", 10), ("bioslam", 4), ("crates/core/src", 8), ("crates/nn/src", 8)]
    {
        let (graph, _) = file_graph_of(dir);
        assert!(graph.len() >= at_least, "too few modules read in {dir}: {:?}", graph.keys());
        let found = cycles(&graph);
        assert!(
            found.is_empty(),
            "import cycles between files of {dir}/ (each list is one cycle's modules): {found:?}"
        );
    }
}

/// The top-level modules of `src/` and the code-map words that stand for several of them.
fn expand(word: &str, top: &BTreeSet<String>) -> Vec<String> {
    match word {
        "learners" => vec!["external".into()],
        w if top.contains(w) => vec![w.to_string()],
        _ => vec![],
    }
}

#[test]
fn no_module_depends_on_what_architecture_md_forbids() {
    let (graph, _) = file_graph();
    let top: BTreeSet<String> =
        graph.keys().filter(|m| !m.is_empty()).map(|m| m.split("::").next().unwrap().to_string()).collect();
    let doc = std::fs::read_to_string(root().join("ARCHITECTURE.md")).unwrap();
    let mut checked = 0;
    let mut violations = Vec::new();
    for line in doc.lines().filter(|l| l.starts_with("| `src/")) {
        let cols: Vec<&str> = line.split(" | ").collect();
        let path = cols[0].trim_start_matches("| `").trim_end_matches('`');
        let module = path.trim_start_matches("src/").trim_end_matches('/').trim_end_matches(".rs").replace('/', "::");
        if !top.contains(&module) {
            continue;
        }
        let last = cols.last().unwrap().trim_end_matches(" |").trim();
        let forbidden: BTreeSet<String> = if last == "everything" {
            top.iter().filter(|t| **t != module).cloned().collect()
        } else {
            last.split([',', ' ']).flat_map(|w| expand(w.trim(), &top)).collect()
        };
        checked += 1;
        for (m, refs) in graph.iter().filter(|(m, _)| is_within(m, &module) && !m.is_empty()) {
            for r in refs {
                let r_top = r.split("::").next().unwrap();
                if forbidden.contains(r_top) {
                    violations.push(format!("{m} uses {r} (ARCHITECTURE.md: `{module}` must not depend on {last})"));
                }
            }
        }
    }
    assert!(checked >= 10, "only {checked} code-map rows of src/ modules were read from ARCHITECTURE.md");
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

#[test]
fn only_the_registry_names_the_baselines() {
    let src = root().join("src");
    let mut offenders = Vec::new();
    for f in rust_files(&src) {
        let rel = f.strip_prefix(root()).unwrap().to_string_lossy().into_owned();
        if rel == "src/registry.rs" || rel == "src/lib.rs" {
            continue;
        }
        let code = code_of(&std::fs::read_to_string(&f).unwrap());
        if code.contains("baselines::") || code.contains("lifelong_baselines") {
            offenders.push(rel);
        }
    }
    assert!(offenders.is_empty(), "files other than src/registry.rs that name a baseline: {offenders:?}");
}

/// BioSLAM is a crate beside the baselines: the harness names it in the registry, and in
/// `bench bench-bioslam` (src/perf/bioslam.rs, which times its phases by name), nowhere else.
#[test]
fn only_the_registry_and_its_benchmark_name_bioslam() {
    let src = root().join("src");
    let mut offenders = Vec::new();
    for f in rust_files(&src) {
        let rel = f.strip_prefix(root()).unwrap().to_string_lossy().into_owned();
        if ["src/registry.rs", "src/lib.rs", "src/perf/bioslam.rs"].contains(&rel.as_str()) {
            continue;
        }
        let code = code_of(&std::fs::read_to_string(&f).unwrap());
        if ["crate::bioslam", "lifelong_bench::bioslam", "lifelong_bioslam"].iter().any(|n| code.contains(n)) {
            offenders.push(rel);
        }
    }
    assert!(offenders.is_empty(), "files that name the bioslam crate: {offenders:?}");
    assert!(!src.join("bioslam").exists() && root().join("bioslam/Cargo.toml").is_file());
}
