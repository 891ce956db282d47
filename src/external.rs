//! `external`: a method in any language, driven as a subprocess over the wire protocol of
//! `docs/external-protocol.md` (version [`PROTOCOL_VERSION`]).
//!
//! The harness starts `command`, sends `hello` and then one request per `Learner` call,
//! each answered by one reply: a 4-byte little-endian header length, a UTF-8 JSON header,
//! then `payload_bytes` bytes of payload (frames or descriptors as little-endian f32 in
//! the header's `shape`, or opaque state bytes). Every call has a timeout; the child's
//! stderr is forwarded line by line to the harness's stderr; a child that exits, hangs,
//! sends a malformed message or a descriptor of the wrong shape or with NaN gives an error
//! naming the method and the call; the child is killed and reaped on every exit path.
use crate::data::{DomainInfo, Frame, FrameShape, Segment};
use crate::error::{Error, Result};
use crate::learner::{Descriptors, EpochStats, Learner, MemoryActivity, MemoryShare, TrainCtx};
use crate::method::{BuildCtx, Method, MethodParams};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::io::{BufRead, Read, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError};
use std::sync::Mutex;
use std::time::Duration;

/// Version of the wire protocol; a client must answer `hello` with the same.
pub const PROTOCOL_VERSION: u64 = 1;
/// Largest JSON header accepted (a larger length prefix is garbage on stdout).
pub const MAX_HEADER_BYTES: usize = 16 << 20;
/// Largest payload accepted in one reply.
pub const MAX_PAYLOAD_BYTES: u64 = 8 << 30;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExternalParams {
    pub command: Vec<String>,
    pub params: toml::Table,
    pub timeout_s: f64,
    pub startup_timeout_s: f64,
    pub shared_memory: bool,
}

impl Default for ExternalParams {
    fn default() -> Self {
        ExternalParams {
            command: Vec::new(),
            params: toml::Table::new(),
            timeout_s: 600.0,
            startup_timeout_s: 60.0,
            shared_memory: true,
        }
    }
}

impl MethodParams for ExternalParams {
    const DOCS: &'static [(&'static str, &'static str)] = &[
        ("command", "program and arguments to start, e.g. [\"python3\", \"my_method.py\"] (relative paths: from the current directory)"),
        ("params", "table handed to the client in `hello` as JSON (the method's own parameters)"),
        ("timeout_s", "seconds the client may take to answer one call before it is killed"),
        ("startup_timeout_s", "seconds the client may take to answer `hello`"),
        ("shared_memory", "hand large frame payloads over as files in /dev/shm when the client supports it (`payload_file` in its hello)"),
    ];

    fn check(&self) -> std::result::Result<(), String> {
        if self.command.is_empty() || self.command[0].is_empty() {
            return Err("command must name the program to start, e.g. command = [\"python3\", \"my_method.py\"]".into());
        }
        if !(self.timeout_s > 0.0 && self.startup_timeout_s > 0.0 && self.timeout_s.is_finite()) {
            return Err(format!(
                "timeout_s and startup_timeout_s must be positive seconds (got {} and {})",
                self.timeout_s, self.startup_timeout_s
            ));
        }
        Ok(())
    }
}

/// One message: JSON header and payload.
#[derive(Debug)]
struct Msg {
    header: Value,
    payload: Vec<u8>,
}

/// Length prefix and JSON header of a message whose payload has `payload_len` bytes.
fn encode_header(header: &Value, payload_len: usize) -> Vec<u8> {
    let mut h = header.clone();
    h["payload_bytes"] = json!(payload_len);
    let text = h.to_string();
    let mut out = Vec::with_capacity(4 + text.len());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
    out
}

/// Reads one message; `Ok(None)` at a clean end of stream.
fn read_msg(r: &mut impl Read) -> std::io::Result<Option<Msg>> {
    let bad = |m: String| std::io::Error::new(std::io::ErrorKind::InvalidData, m);
    let mut len = [0u8; 4];
    match r.read_exact(&mut len) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(e),
    }
    let n = u32::from_le_bytes(len) as usize;
    if n > MAX_HEADER_BYTES {
        return Err(bad(format!(
            "malformed message: header length {n} exceeds {MAX_HEADER_BYTES} bytes (bytes {:?} = {:?}); \
             is the client printing to stdout? Print to stderr: stdout carries the protocol",
            len,
            String::from_utf8_lossy(&len)
        )));
    }
    let mut text = vec![0u8; n];
    r.read_exact(&mut text)?;
    let header: Value = serde_json::from_slice(&text).map_err(|e| {
        bad(format!(
            "malformed message: the header is not JSON ({e}): {:?}",
            String::from_utf8_lossy(&text[..n.min(80)])
        ))
    })?;
    if !header.is_object() || !header.get("type").is_some_and(|t| t.is_string()) {
        return Err(bad(format!("malformed message: the header is not an object with a string `type`: {header}")));
    }
    let pb = header.get("payload_bytes").and_then(|v| v.as_u64()).unwrap_or(0);
    if pb > MAX_PAYLOAD_BYTES {
        return Err(bad(format!("malformed message: payload of {pb} bytes exceeds {MAX_PAYLOAD_BYTES}")));
    }
    let mut payload = vec![0u8; pb as usize];
    r.read_exact(&mut payload)?;
    Ok(Some(Msg { header, payload }))
}

/// Pipe buffers of 1 MiB instead of 64 KiB (Linux): a 200-frame request is ~10 MB, and
/// each buffer-full costs the two processes a context switch.
fn widen_pipes(child: &Child) {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        let fds = [child.stdin.as_ref().map(|p| p.as_raw_fd()), child.stdout.as_ref().map(|p| p.as_raw_fd())];
        for fd in fds.into_iter().flatten() {
            // SAFETY: fcntl on a pipe descriptor we own; failure (e.g. above the system's
            // pipe-max-size) leaves the default size, which is only slower.
            unsafe {
                libc::fcntl(fd, libc::F_SETPIPE_SZ, 1 << 20);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = child;
}

/// The running child and its pipes.
struct Conn {
    child: Child,
    stdin: Option<ChildStdin>,
    replies: Receiver<std::io::Result<Option<Msg>>>,
    dead: Option<String>,
}

impl Conn {
    /// Kills and reaps the child (idempotent).
    fn kill(&mut self) {
        self.stdin = None;
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    fn exit_status(&mut self) -> String {
        // Give a child that is exiting a moment to be reaped with its status.
        for _ in 0..50 {
            if let Ok(Some(s)) = self.child.try_wait() {
                return format!("exited ({s})");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        "closed its stdout".into()
    }
}

pub struct External {
    desc: String,
    dim: usize,
    parameters: usize,
    keeps_raw: bool,
    /// Directory for `payload_file` requests (the client supports them and /dev/shm exists).
    shm: Option<std::path::PathBuf>,
    files: std::sync::atomic::AtomicU64,
    shape: FrameShape,
    timeout: Duration,
    conn: Mutex<Conn>,
}

impl Method for External {
    type Params = ExternalParams;
    const NAME: &'static str = "external";
    const SUMMARY: &'static str =
        "a method in any language, run as a subprocess over docs/external-protocol.md (Python client: clients/python)";

    fn build(p: ExternalParams, ctx: &BuildCtx) -> Result<Self> {
        let desc = format!("external `{}`", p.command.join(" "));
        let d2 = desc.clone();
        let fail = move |m: String| Error::learner(&d2, "start", m);
        let mut child = Command::new(&p.command[0])
            .args(&p.command[1..])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| fail(format!("cannot start `{}`: {e}", p.command[0])))?;
        widen_pipes(&child);
        let stdout = child.stdout.take().ok_or_else(|| fail("no stdout pipe".into()))?;
        let stderr = child.stderr.take().ok_or_else(|| fail("no stderr pipe".into()))?;
        let stdin = child.stdin.take();
        let (tx, replies) = channel();
        std::thread::spawn(move || {
            let mut r = std::io::BufReader::new(stdout);
            loop {
                let m = read_msg(&mut r);
                let stop = !matches!(m, Ok(Some(_)));
                if tx.send(m).is_err() || stop {
                    break;
                }
            }
        });
        let prefix = desc.clone();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                eprintln!("[{prefix}] {line}");
            }
        });
        let mut ext = External {
            desc,
            dim: 0,
            parameters: 0,
            keeps_raw: false,
            shm: None,
            files: std::sync::atomic::AtomicU64::new(0),
            shape: ctx.shape,
            timeout: Duration::from_secs_f64(p.timeout_s),
            conn: Mutex::new(Conn { child, stdin, replies, dead: None }),
        };
        let params = serde_json::to_value(&p.params)
            .map_err(|e| Error::learner(&ext.desc, "hello", format!("params do not convert to JSON: {e}")))?;
        let hello = json!({
            "type": "hello",
            "version": PROTOCOL_VERSION,
            "frame_shape": [ctx.shape.channels, ctx.shape.height, ctx.shape.width],
            "seed": ctx.seed,
            "params": params,
        });
        let reply = ext.call_with("hello", hello, Vec::new(), Duration::from_secs_f64(p.startup_timeout_s))?;
        let h = &reply.header;
        let v = h.get("version").and_then(|v| v.as_u64());
        if v != Some(PROTOCOL_VERSION) {
            return Err(
                ext.fatal("hello", format!("speaks protocol version {v:?}; the harness speaks {PROTOCOL_VERSION}"))
            );
        }
        ext.dim = match h.get("descriptor_dim").and_then(|v| v.as_u64()) {
            Some(d) if d > 0 => d as usize,
            _ => return Err(ext.fatal("hello", "the reply must give `descriptor_dim` ≥ 1".into())),
        };
        ext.parameters = h.get("parameters").and_then(|v| v.as_u64()).unwrap_or(0) as usize;
        ext.keeps_raw = h.get("keeps_raw_frames").and_then(|v| v.as_bool()).unwrap_or(false);
        let shm = std::path::Path::new("/dev/shm");
        if p.shared_memory && h.get("payload_file").and_then(|v| v.as_bool()) == Some(true) && shm.is_dir() {
            ext.shm = Some(shm.to_path_buf());
        }
        Ok(ext)
    }
}

impl External {
    /// An error naming the method and the call, after which the child is gone.
    fn fatal(&self, call: &str, message: String) -> Error {
        let mut c = self.conn.lock().unwrap_or_else(|e| e.into_inner());
        c.kill();
        c.dead = Some(format!("it failed earlier, in `{call}`"));
        Error::learner(&self.desc, call, message)
    }

    fn call(&self, call: &str, header: Value, payload: Vec<u8>) -> Result<Msg> {
        self.call_with(call, header, payload, self.timeout)
    }

    /// Sends one request and waits for its reply.
    fn call_with(&self, call: &str, header: Value, payload: Vec<u8>, timeout: Duration) -> Result<Msg> {
        let mut c = self.conn.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(why) = &c.dead {
            return Err(Error::learner(&self.desc, call, format!("the client is not running ({why})")));
        }
        let head = encode_header(&header, payload.len());
        let die = |c: &mut Conn, m: String| {
            c.kill();
            c.dead = Some(format!("it failed in `{call}`"));
            Err(Error::learner(&self.desc, call, m))
        };
        // A request that fits in a pipe's default buffer (64 KiB) is written here: the pipe
        // is empty at every request (the client reads a request whole before it replies),
        // so the write cannot block. A larger one is written from a helper thread, so that a
        // child that stops reading cannot block the harness past the timeout.
        let Some(mut stdin) = c.stdin.take() else { return die(&mut c, "stdin is closed".into()) };
        let writer = if head.len() + payload.len() <= 64 << 10 {
            let r = stdin.write_all(&head).and_then(|_| stdin.write_all(&payload)).and_then(|_| stdin.flush());
            if let Err(e) = r {
                return die(&mut c, format!("cannot write the request: {e}"));
            }
            c.stdin = Some(stdin);
            None
        } else {
            Some(std::thread::spawn(move || {
                let r = stdin.write_all(&head).and_then(|_| stdin.write_all(&payload)).and_then(|_| stdin.flush());
                (stdin, r)
            }))
        };
        let reply = c.replies.recv_timeout(timeout);
        let reply = match reply {
            Ok(Ok(Some(m))) => m,
            Ok(Ok(None)) | Err(RecvTimeoutError::Disconnected) => {
                let status = c.exit_status();
                return die(&mut c, format!("the client {status} instead of answering"));
            }
            Ok(Err(e)) => return die(&mut c, e.to_string()),
            Err(RecvTimeoutError::Timeout) => {
                return die(
                    &mut c,
                    format!("no reply within {:.1} s (timeout_s); the client was killed", timeout.as_secs_f64()),
                )
            }
        };
        if let Some(writer) = writer {
            match writer.join() {
                Ok((stdin, Ok(()))) => c.stdin = Some(stdin),
                Ok((_, Err(e))) => return die(&mut c, format!("cannot write the request: {e}")),
                Err(_) => return die(&mut c, "the writer thread panicked".into()),
            }
        }
        let kind = reply.header["type"].as_str().unwrap_or("");
        if kind == "error" {
            let m = reply.header.get("message").and_then(|m| m.as_str()).unwrap_or("(no message)").to_string();
            return die(&mut c, format!("the client reported an error: {m}"));
        }
        let expected = match call {
            "describe" => "descriptors",
            "train_epoch" => "epoch",
            "save_state" => "state",
            "memory" => "memory",
            "hello" => "hello",
            _ => "ok",
        };
        if kind != expected && !(call == "save_state" && kind == "unsupported") {
            return die(&mut c, format!("expected a `{expected}` reply, got `{kind}`"));
        }
        Ok(reply)
    }

    /// A request carrying frames: inline, or (at least 1 MiB, client and machine willing)
    /// as a file in /dev/shm that the client maps, removed once the reply is in.
    fn call_frames(&self, call: &str, mut header: Value, frames: &[Frame]) -> Result<Msg> {
        let bytes: usize = frames.iter().map(|f| f.data.len() * 4).sum();
        let Some(dir) = self.shm.as_ref().filter(|_| bytes >= 1 << 20 && cfg!(target_endian = "little")) else {
            return self.call(call, header, Self::frames_payload(frames));
        };
        let n = self.files.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path = dir.join(format!("lifelong-bench-{}-{:p}-{n}.f32", std::process::id(), self as *const Self));
        let written = (|| -> std::io::Result<()> {
            let mut f = std::fs::File::create(&path)?;
            for fr in frames {
                f.write_all(bytemuck::cast_slice::<f32, u8>(&fr.data))?;
            }
            Ok(())
        })();
        if written.is_err() {
            let _ = std::fs::remove_file(&path);
            return self.call(call, header, Self::frames_payload(frames));
        }
        header["payload_file"] = json!({"path": path.display().to_string(), "bytes": bytes});
        let reply = self.call(call, header, Vec::new());
        let _ = std::fs::remove_file(&path);
        reply
    }

    fn frames_payload(frames: &[Frame]) -> Vec<u8> {
        let mut out = vec![0u8; frames.iter().map(|f| f.data.len() * 4).sum()];
        let mut chunks = out.chunks_exact_mut(4);
        for f in frames {
            // The frame's values first: zip stops on them without taking a chunk too many.
            for (v, dst) in f.data.iter().zip(chunks.by_ref()) {
                dst.copy_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    fn segment_header(kind: &str, segment: &Segment, ctx: &TrainCtx, shape: FrameShape) -> Value {
        let metas: Vec<Value> = segment
            .frames
            .iter()
            .map(|f| {
                let m = &f.meta;
                json!({"id": m.id.0, "trajectory": m.trajectory, "visit": m.visit, "index": m.index,
                       "position": m.position, "yaw": m.yaw, "timestamp": m.timestamp})
            })
            .collect();
        json!({
            "type": kind,
            "segment": {"index": segment.index, "index_in_trajectory": segment.index_in_trajectory,
                        "domain": segment.domain, "trajectory": segment.trajectory},
            "global_epoch": ctx.global_epoch,
            "epoch_in_segment": ctx.epoch_in_segment,
            "seed": ctx.seed,
            "positive_radius_m": ctx.positive_radius_m,
            "negative_radius_m": ctx.negative_radius_m,
            "frames": metas,
            "shape": [segment.frames.len(), shape.channels, shape.height, shape.width],
        })
    }
}

impl Drop for External {
    fn drop(&mut self) {
        let alive = self.conn.get_mut().map(|c| c.dead.is_none()).unwrap_or(false);
        if alive {
            // A polite goodbye first, then kill and reap whatever the answer.
            let _ = self.call_with("shutdown", json!({"type": "shutdown"}), Vec::new(), Duration::from_secs(5));
        }
        let c = self.conn.get_mut().unwrap_or_else(|e| e.into_inner());
        c.kill();
    }
}

impl Learner for External {
    fn name(&self) -> &str {
        &self.desc
    }

    fn descriptor_dim(&self) -> usize {
        self.dim
    }

    fn begin_domain(&mut self, domain: &DomainInfo) -> Result<()> {
        self.call(
            "begin_domain",
            json!({"type": "begin_domain", "domain": domain.name, "modality": domain.modality,
                   "stream_index": domain.stream_index}),
            Vec::new(),
        )?;
        Ok(())
    }

    fn train_epoch(&mut self, segment: &Segment, ctx: &mut TrainCtx) -> Result<EpochStats> {
        let h = Self::segment_header("train_epoch", segment, ctx, self.shape);
        let reply = self.call_frames("train_epoch", h, &segment.frames)?;
        let loss = reply.header.get("loss").and_then(|v| v.as_f64());
        let samples = reply.header.get("samples").and_then(|v| v.as_u64()).unwrap_or(0) as usize;
        let terms = match reply.header.get("terms") {
            None | Some(serde_json::Value::Null) => Default::default(),
            Some(serde_json::Value::Object(m)) => m
                .iter()
                .map(|(k, v)| {
                    v.as_f64()
                        .map(|x| (k.clone(), x))
                        .ok_or_else(|| self.fatal("train_epoch", format!("reply's `terms.{k}` is not a number: {v}")))
                })
                .collect::<Result<_>>()?,
            Some(v) => {
                return Err(self.fatal("train_epoch", format!("reply's `terms` must be an object of numbers, got {v}")))
            }
        };
        Ok(EpochStats { loss, samples, terms })
    }

    fn end_segment(&mut self, segment: &Segment, ctx: &mut TrainCtx) -> Result<()> {
        let h = Self::segment_header("end_segment", segment, ctx, self.shape);
        self.call_frames("end_segment", h, &segment.frames)?;
        Ok(())
    }

    fn describe(&self, frames: &[Frame]) -> Result<Descriptors> {
        crate::learner::check_shapes(&self.desc, "describe", self.shape, frames)?;
        let s = self.shape;
        let h = json!({"type": "describe", "shape": [frames.len(), s.channels, s.height, s.width]});
        let reply = self.call_frames("describe", h, frames)?;
        let shape: Option<Vec<u64>> =
            reply.header.get("shape").and_then(|v| v.as_array()).map(|a| a.iter().filter_map(|x| x.as_u64()).collect());
        let want = vec![frames.len() as u64, self.dim as u64];
        if shape.as_ref() != Some(&want) {
            return Err(self.fatal(
                "describe",
                format!("descriptors of shape {shape:?}, expected {want:?} (frames × descriptor_dim)"),
            ));
        }
        if reply.payload.len() != frames.len() * self.dim * 4 {
            return Err(self.fatal(
                "describe",
                format!(
                    "payload of {} bytes, expected {} (little-endian f32)",
                    reply.payload.len(),
                    frames.len() * self.dim * 4
                ),
            ));
        }
        let data: Vec<f32> =
            reply.payload.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(
                self.fatal("describe", format!("descriptor row {} has a non-finite value ({})", i / self.dim, data[i]))
            );
        }
        Descriptors::from_vec(frames.len(), self.dim, data)
    }

    fn memory(&self) -> Option<MemoryActivity> {
        let reply = self.call("memory", json!({"type": "memory"}), Vec::new()).ok()?;
        let a = reply.header.get("activity")?.as_object()?;
        let u = |k: &str| a.get(k).and_then(|v| v.as_u64()).unwrap_or(0);
        let shares = a
            .get("shares")
            .and_then(|v| v.as_array())
            .map(|arr| {
                arr.iter()
                    .filter_map(|s| {
                        Some(MemoryShare {
                            kind: s.get("kind")?.as_str()?.to_string(),
                            group: s.get("group")?.as_str()?.to_string(),
                            share: s.get("share")?.as_f64()?,
                            reward_ratio: s.get("reward_ratio").and_then(|v| v.as_f64()),
                        })
                    })
                    .collect()
            })
            .unwrap_or_default();
        Some(MemoryActivity {
            store_bytes: u("store_bytes"),
            static_traces: u("static_traces") as usize,
            clusters: u("clusters") as usize,
            dynamic_traces: u("dynamic_traces") as usize,
            replays: u("replays"),
            shares,
            quantities: Vec::new(),
        })
    }

    fn parameter_count(&self) -> usize {
        self.parameters
    }

    fn keeps_raw_frames(&self) -> bool {
        self.keeps_raw
    }

    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        let reply = self.call("save_state", json!({"type": "save_state"}), Vec::new())?;
        if reply.header["type"] == "unsupported" {
            return Ok(None);
        }
        Ok(Some(reply.payload))
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        self.call("load_state", json!({"type": "load_state"}), bytes.to_vec())?;
        Ok(())
    }
}
