//! The `external` method: a Python client (clients/python) driven over the wire protocol.
//! Needs `python3` on PATH (standard library only).
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bench() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bench"))
}

fn protocol(dir: &Path, methods: &str, seeds: &str) -> PathBuf {
    let p = dir.join("p.toml");
    let text = format!(
        "name = \"ext\"\ndatasets_file = \"{}\"\ndataset = \"toy-city-small\"\ndomains = [\"area1\", \"area2\", \"area3\"]\n\
         segment_length = 6\nepochs_per_segment = 2\neval_every = 3\nrecall_k = 8\nseeds = {seeds}\n{methods}",
        repo().join("datasets.toml").display()
    );
    std::fs::write(&p, text).unwrap();
    p
}

/// The numpy-free `raw` client gives, row for row, the CSVs of the built-in `raw`.
#[test]
fn python_raw_client_matches_the_builtin_raw_to_the_last_digit() {
    let dir = tempfile::tempdir().unwrap();
    let example = repo().join("clients/python/examples/raw.py");
    let methods = format!(
        "[methods.raw]\n[methods.raw.variants.all]\nchannels = \"all\"\nheight = 8\nwidth = 12\ncenter = true\n\
         [methods.raw-py]\nkind = \"external\"\ncommand = [\"python3\", \"{0}\"]\nparams = {{ height = 16, width = 16 }}\n\
         [methods.raw-py.variants.all]\nparams = {{ channels = \"all\", height = 8, width = 12, center = true }}\n",
        example.display()
    );
    let p = protocol(dir.path(), &methods, "[3, 4]");
    let out = dir.path().join("o");
    let o = bench().args(["run", "--quiet", "--out"]).arg(&out).arg(&p).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "curves.csv",
        "recall_at_k.csv",
        "r_matrix.csv",
        "continual_metrics.csv",
        "queries.csv",
        "pca.csv",
        "train.csv",
    ] {
        let text = std::fs::read_to_string(out.join(f)).unwrap();
        let rows = |m: &str| -> Vec<String> {
            text.lines()
                .filter(|l| l.starts_with(&format!("{m},")))
                .map(|l| l.split_once(',').unwrap().1.to_string())
                .collect()
        };
        let (a, b) = (rows("raw"), rows("raw-py"));
        assert!(!a.is_empty(), "{f}: no raw rows");
        assert_eq!(a, b, "{f}: the external raw differs from the built-in one");
    }
    for v in ["default", "all"] {
        for s in ["3", "4"] {
            let a = std::fs::read(out.join(format!("similarity/raw__{v}__seed{s}__after-area2__area3.csv"))).unwrap();
            let b =
                std::fs::read(out.join(format!("similarity/raw-py__{v}__seed{s}__after-area2__area3.csv"))).unwrap();
            assert!(a == b, "similarity {v} {s}");
        }
    }
}

/// A client's loss terms reach `losses.csv`, one row per epoch and term, next to the
/// total in `train.csv`.
#[test]
fn a_clients_loss_terms_are_written_to_losses_csv() {
    let dir = tempfile::tempdir().unwrap();
    let script = repo().join("tests/fixtures/external/misbehave.py");
    let methods = format!(
        "[methods.ok]\nkind = \"external\"\ncommand = [\"python3\", \"{}\", \"terms\", \"{}\"]\n",
        script.display(),
        dir.path().join("pid").display()
    );
    let p = protocol(dir.path(), &methods, "[0]");
    let out = dir.path().join("o");
    let o = bench().args(["run", "--quiet", "--out"]).arg(&out).arg(&p).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let train = std::fs::read_to_string(out.join("train.csv")).unwrap();
    let losses = std::fs::read_to_string(out.join("losses.csv")).unwrap();
    let epochs = train.lines().skip(1).count();
    assert!(epochs > 0);
    assert_eq!(losses.lines().next(), Some("method,variant,seed,epoch,segment,train_domain,term,value"));
    let rows: Vec<&str> = losses.lines().skip(1).collect();
    assert_eq!(rows.len(), 2 * epochs, "two terms per epoch");
    assert!(rows[0].starts_with("ok,default,0,1,0,area1,") && rows[0].ends_with(",gan,0.5"), "{}", rows[0]);
    assert!(rows[1].ends_with(",loc,1"), "{}", rows[1]);
    assert!(train.lines().nth(1).unwrap().ends_with(",1.5,3"), "{train}");
}

fn alive(pid: u32) -> bool {
    // A zombie counts as gone only once reaped; the harness reaps its children itself.
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok()
}

/// Every way a client can go wrong gives a clear error naming the call, within the
/// timeout, and leaves no process behind.
#[test]
fn misbehaving_clients_fail_cleanly_and_leave_no_process() {
    let script = repo().join("tests/fixtures/external/misbehave.py");
    let cases = [
        ("crash", "`describe`", "exited"),
        ("hang", "`describe`", "no reply within 2.0 s"),
        ("hang-hello", "`hello`", "no reply within 2.0 s"),
        ("raise", "`describe`", "CUDA out of memory (pretend)"),
        ("shape", "`describe`", "expected [12, 4]"),
        ("rows", "`describe`", "expected [12, 4]"),
        ("nan", "`describe`", "non-finite value (NaN)"),
        ("garbage", "`hello`", "printing to stdout"),
        ("version", "`hello`", "harness speaks protocol 1, client 99"),
    ];
    for (mode, call, needle) in cases {
        let dir = tempfile::tempdir().unwrap();
        let pid_file = dir.path().join("pid");
        let methods = format!(
            "[methods.bad]\nkind = \"external\"\ncommand = [\"python3\", \"{}\", \"{mode}\", \"{}\"]\ntimeout_s = 2.0\nstartup_timeout_s = 2.0\n",
            script.display(),
            pid_file.display()
        );
        let p = protocol(dir.path(), &methods, "[0]");
        let t = std::time::Instant::now();
        let o = bench().args(["run", "--quiet", "--out"]).arg(dir.path().join("o")).arg(&p).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{mode}: {err}");
        assert!(!err.contains("panicked"), "{mode}: {err}");
        assert!(err.contains("external `python3") && err.contains(call) && err.contains(needle), "{mode}: {err}");
        assert!(t.elapsed().as_secs_f64() < 20.0, "{mode}: took {:?}", t.elapsed());
        let pid: u32 = std::fs::read_to_string(&pid_file).unwrap().trim().parse().unwrap();
        let gone = (0..100).any(|_| {
            std::thread::sleep(std::time::Duration::from_millis(20));
            !alive(pid)
        });
        assert!(gone, "{mode}: client {pid} is still running");
    }
}

/// In-process: a failed call kills and reaps the child at once (no zombie while the
/// harness keeps running), and the learner then refuses further calls clearly.
#[test]
fn a_failed_call_reaps_the_child_inside_the_harness() {
    use lifelong_bench::data::FrameShape;
    use lifelong_bench::learner::Learner;
    use lifelong_bench::method::BuildCtx;
    use lifelong_bench::registry::Registry;
    let dir = tempfile::tempdir().unwrap();
    let pid_file = dir.path().join("pid");
    let script = repo().join("tests/fixtures/external/misbehave.py");
    let mut params = toml::Table::new();
    params.insert(
        "command".into(),
        toml::Value::Array(
            ["python3", &script.display().to_string(), "crash", &pid_file.display().to_string()]
                .iter()
                .map(|s| toml::Value::String(s.to_string()))
                .collect(),
        ),
    );
    let shape = FrameShape { channels: 1, height: 2, width: 2 };
    let spec = Registry::builtin().get("external").unwrap().clone();
    let learner: Box<dyn Learner> = spec.build(&params, &BuildCtx { seed: 0, shape }).unwrap();
    let pid: u32 = std::fs::read_to_string(&pid_file).unwrap().trim().parse().unwrap();
    assert!(alive(pid));
    let frames = vec![lifelong_bench::data::test_frame(shape, vec![0.5; 4])];
    let e = learner.describe(&frames).unwrap_err().to_string();
    assert!(e.contains("exited") && e.contains("describe"), "{e}");
    assert!(!alive(pid), "the crashed client was not reaped");
    let e = learner.describe(&frames).unwrap_err().to_string();
    assert!(e.contains("not running"), "{e}");
}

/// Requests of at least 1 MiB go through a file in /dev/shm (when the client supports it):
/// the descriptors are the built-in `raw`'s, bit for bit, and no file is left behind.
#[test]
fn large_requests_through_shared_memory_give_the_same_descriptors() {
    use lifelong_bench::data::{test_frame, Frame, FrameId, FrameShape};
    use lifelong_bench::method::BuildCtx;
    use lifelong_bench::registry::Registry;
    if !Path::new("/dev/shm").is_dir() {
        eprintln!("no /dev/shm: the inline path is covered by the other tests");
        return;
    }
    let shape = FrameShape { channels: 3, height: 64, width: 64 };
    let frames: Vec<Frame> = (0..24u32)
        .map(|i| {
            let mut f = test_frame(
                shape,
                (0..shape.len())
                    .map(|k| ((k as u32).wrapping_mul(2654435761u32).wrapping_add(i * 97) % 1000) as f32 / 999.0)
                    .collect(),
            );
            (f.meta.id, f.meta.index) = (FrameId(i), i);
            f
        })
        .collect();
    assert!(frames.len() * shape.len() * 4 >= 1 << 20);
    let reg = Registry::builtin();
    let ctx = BuildCtx { seed: 0, shape };
    let mut params = toml::Table::new();
    params.insert(
        "command".into(),
        toml::Value::Array(vec![
            toml::Value::String("python3".into()),
            toml::Value::String(repo().join("clients/python/examples/raw.py").display().to_string()),
        ]),
    );
    let ext = reg.get("external").unwrap().build(&params, &ctx).unwrap();
    let builtin = reg.get("raw").unwrap().build(&toml::Table::new(), &ctx).unwrap();
    let (a, b) = (ext.describe(&frames).unwrap(), builtin.describe(&frames).unwrap());
    assert_eq!((a.rows, a.dim), (b.rows, b.dim));
    assert!(a.data.iter().zip(&b.data).all(|(x, y)| x.to_bits() == y.to_bits()), "descriptors differ");
    let mine = format!("lifelong-bench-{}-", std::process::id());
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with(&mine))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}
