//! The real datasets' file readers: round trips, a cross-check against an independent PCD
//! writer (`pcd-rs`), hand-made files with every layout, each kind of bad file, and
//! property tests over random and mutated bytes (no panic, bounded allocation).
use lifelong_bench::formats::{self, kitti, npy, pcd, poses, Location, NonFinite, PointCloud};
use proptest::prelude::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;

/// Records the largest single allocation of each thread, so the tests can check that no
/// header makes a reader allocate more than its input justifies.
struct Largest;
thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}
fn note(size: usize) {
    let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
}
/// The largest allocation of this thread since the last call.
fn take_largest() -> usize {
    LARGEST.with(|l| l.replace(0))
}
unsafe impl GlobalAlloc for Largest {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note(l.size());
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        note(new);
        unsafe { System.realloc(p, l, new) }
    }
}
#[global_allocator]
static ALLOC: Largest = Largest;

/// Bound on one allocation while reading an input of at most a few KiB.
const ALLOCATION_BOUND: usize = 1 << 20;

fn cloud(n: usize, with_intensity: bool) -> PointCloud {
    let points: Vec<[f32; 3]> =
        (0..n).map(|i| [i as f32 * 0.5 - 3.0, (i * 7 % 11) as f32 - 5.25, (i % 3) as f32 * 0.125]).collect();
    let intensity = with_intensity.then(|| (0..n).map(|i| (i % 5) as f32 * 0.2).collect());
    PointCloud { points, intensity }
}

const ENCODINGS: [pcd::Encoding; 3] = [pcd::Encoding::Ascii, pcd::Encoding::Binary, pcd::Encoding::BinaryCompressed];

#[test]
fn pcd_round_trip_in_every_encoding() {
    let p = Path::new("c.pcd");
    for with_i in [false, true] {
        let c = cloud(300, with_i);
        for enc in ENCODINGS {
            let bytes = pcd::write(&c, enc);
            assert_eq!(pcd::read(p, &bytes).unwrap(), c, "{enc:?} intensity {with_i}");
        }
    }
    // An empty cloud is a valid file with no points.
    for enc in ENCODINGS {
        assert!(pcd::read(p, &pcd::write(&PointCloud::default(), enc)).unwrap().is_empty());
    }
}

#[test]
fn pcd_files_written_by_pcd_rs_read_back_equal() {
    use pcd_rs::{DataKind, DynRecord, DynWriter, Field, Schema, ValueKind, WriterInit};
    let dir = tempfile::tempdir().unwrap();
    let c = cloud(500, true);
    for (kind, name) in [(DataKind::Ascii, "a"), (DataKind::Binary, "b"), (DataKind::BinaryCompressed, "c")] {
        let path = dir.path().join(format!("{name}.pcd"));
        let schema = vec![
            ("x", ValueKind::F32, 1),
            ("y", ValueKind::F32, 1),
            ("z", ValueKind::F32, 1),
            ("intensity", ValueKind::F32, 1),
        ];
        let mut w: DynWriter<_> = WriterInit {
            width: c.len() as u64,
            height: 1,
            viewpoint: Default::default(),
            data_kind: kind,
            schema: Some(Schema::from_iter(schema)),
            version: None,
        }
        .create(&path)
        .unwrap();
        for (i, q) in c.points.iter().enumerate() {
            let it = c.intensity.as_ref().unwrap()[i];
            w.push(&DynRecord(vec![
                Field::F32(vec![q[0]]),
                Field::F32(vec![q[1]]),
                Field::F32(vec![q[2]]),
                Field::F32(vec![it]),
            ]))
            .unwrap();
        }
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(pcd::read(&path, &bytes).unwrap(), c, "{name}");
    }
}

/// A binary PCD with padding fields, a `count` > 1 field, mixed types (F8, I2, U1) and
/// reordered xyz, built byte by byte.
fn mixed_layout(binary_compressed: bool) -> (Vec<u8>, PointCloud) {
    let n = 4;
    let header = format!(
        "# made by hand\nVERSION .7\nFIELDS _ z normal x intensity y _\nSIZE 1 8 4 4 2 4 1\nTYPE U F F F I F U\nCOUNT 3 1 3 1 1 1 2\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA {}\n",
        if binary_compressed { "binary_compressed" } else { "binary" }
    );
    let mut c = PointCloud { points: vec![], intensity: Some(vec![]) };
    // Fields as (bytes of each point).
    let mut cols: Vec<Vec<Vec<u8>>> = vec![vec![]; 7];
    for i in 0..n {
        let (x, y, z) = (i as f32 + 0.5, -(i as f32) * 2.0, 100.0 + i as f64 * 0.25);
        let it = -(i as i16) * 300;
        c.points.push([x, y, z as f32]);
        c.intensity.as_mut().unwrap().push(it as f32);
        cols[0].push(vec![0xAA; 3]);
        cols[1].push(z.to_le_bytes().to_vec());
        cols[2].push([1.0f32, 2.0, 3.0].iter().flat_map(|v| v.to_le_bytes()).collect());
        cols[3].push(x.to_le_bytes().to_vec());
        cols[4].push(it.to_le_bytes().to_vec());
        cols[5].push(y.to_le_bytes().to_vec());
        cols[6].push(vec![0x55; 2]);
    }
    let mut bytes = header.into_bytes();
    if binary_compressed {
        let soa: Vec<u8> = cols.iter().flat_map(|f| f.iter().flatten().copied()).collect();
        let z = formats::lzf::compress(&soa);
        bytes.extend_from_slice(&(z.len() as u32).to_le_bytes());
        bytes.extend_from_slice(&(soa.len() as u32).to_le_bytes());
        bytes.extend_from_slice(&z);
    } else {
        for i in 0..n {
            for f in &cols {
                bytes.extend_from_slice(&f[i]);
            }
        }
    }
    (bytes, c)
}

#[test]
fn pcd_padding_count_and_mixed_types() {
    for bc in [false, true] {
        let (bytes, want) = mixed_layout(bc);
        assert_eq!(pcd::read(Path::new("m.pcd"), &bytes).unwrap(), want, "binary_compressed {bc}");
    }
    let ascii = "VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3 4278190080\n-1.5 0 2e1 0\n";
    let c = pcd::read(Path::new("a.pcd"), ascii.as_bytes()).unwrap();
    assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [-1.5, 0.0, 20.0]]);
    assert_eq!(c.intensity, None, "rgb is not an intensity");
}

fn err_of(bytes: &[u8]) -> formats::FormatError {
    pcd::read(Path::new("bad.pcd"), bytes).unwrap_err()
}

#[test]
fn pcd_bad_files_get_clear_errors() {
    let good = pcd::write(&cloud(50, false), pcd::Encoding::Binary);
    let n = good.len();
    // Truncated: the header says 50 points, the data holds fewer.
    let e = err_of(&good[..n - 7]);
    assert!(e.message.contains("truncated") && e.message.contains("50 points"), "{e}");
    assert_eq!(e.at, Some(Location::Byte(n - 7)));
    // Unknown field type.
    let text = String::from_utf8_lossy(&pcd::write(&cloud(3, false), pcd::Encoding::Ascii)).to_string();
    let e = err_of(text.replace("TYPE F F F", "TYPE F Q F").as_bytes());
    assert!(e.message.contains("TYPE `Q`"), "{e}");
    assert_eq!(e.at, Some(Location::Line(5)), "line 1 is the comment, TYPE the fifth");
    // Wrong DATA keyword.
    let e = err_of(text.replace("DATA ascii", "DATA zip").as_bytes());
    assert!(e.message.contains("DATA `zip`"), "{e}");
    // Missing z field; more values on a line than the fields.
    assert!(err_of(text.replace("FIELDS x y z", "FIELDS x y w").as_bytes()).message.contains("no `z` field"));
    let e = err_of(text.replace("\n-3.0 ", "\n-3.0 9 ").as_bytes());
    assert!(e.message.contains("4 values, the fields need 3"), "{e}");
    assert!(matches!(e.at, Some(Location::Line(_))));
    // Not a number on a data line.
    assert!(err_of(text.replace("DATA ascii\n-3.0", "DATA ascii\nabc").as_bytes())
        .message
        .contains("`abc` is not a number"));
    // LZF stream that does not decompress to the declared size.
    let mut bc = pcd::write(&cloud(50, false), pcd::Encoding::BinaryCompressed);
    let data = bc.windows(22).position(|w| w == b"DATA binary_compressed").unwrap() + 23;
    let declared = u32::from_le_bytes(bc[data + 4..data + 8].try_into().unwrap());
    bc[data + 4..data + 8].copy_from_slice(&(declared + 12).to_le_bytes());
    assert!(err_of(&bc).message.contains("uncompressed size"), "sizes disagree with points × record");
    let mut bc = pcd::write(&cloud(50, false), pcd::Encoding::BinaryCompressed);
    let last = bc.len() - 1;
    bc.truncate(last); // stream one byte short, compressed size now past the end
    assert!(err_of(&bc).message.contains("truncated"));
    let mut bc = pcd::write(&cloud(50, false), pcd::Encoding::BinaryCompressed);
    bc[data + 8] = 0xE0; // a back reference at the very start: nothing to refer to
    let e = err_of(&bc);
    assert!(e.message.contains("LZF"), "{e}");
    // A header claiming 2^40 points of a tiny file: refused without allocating it.
    take_largest();
    let huge = text.replace("POINTS 3", "POINTS 1099511627776").replace("DATA ascii", "DATA binary");
    assert!(err_of(huge.as_bytes()).message.contains("truncated"));
    assert!(take_largest() <= ALLOCATION_BOUND);
    // Not a PCD at all.
    assert!(err_of(b"\x89PNG\r\n\x1a\n").to_string().starts_with("bad.pcd"));
}

#[test]
fn non_finite_points_are_an_error_or_dropped() {
    let mut c = cloud(5, true);
    c.points[3][1] = f32::NAN;
    let p = Path::new("n.pcd");
    let read = pcd::read(p, &pcd::write(&c, pcd::Encoding::Ascii)).unwrap();
    let e = formats::check_finite(p, read.clone(), NonFinite::Error).unwrap_err();
    assert!(e.message.contains("point 3") && e.message.contains("non_finite"), "{e}");
    let kept = formats::check_finite(p, read, NonFinite::Drop).unwrap();
    assert_eq!(kept.len(), 4);
    assert_eq!(kept.intensity.as_ref().unwrap().len(), 4);
    assert_eq!(kept.points[3], c.points[4]);
}

#[test]
fn npy_round_trips_in_every_byte_order_and_layout() {
    let p = Path::new("poses_6d.npy");
    let data: Vec<f64> = (0..30).map(|i| i as f64 * 0.75 - 4.0).collect();
    for f32v in [false, true] {
        for fortran in [false, true] {
            for be in [false, true] {
                let bytes = npy::write_f64(&[5, 6], &data, f32v, fortran, be);
                let (n, got) = npy::read_matrix(p, &bytes, 6).unwrap();
                assert_eq!(n, 5);
                assert_eq!(got, data, "f32 {f32v} fortran {fortran} big-endian {be}");
            }
        }
    }
}

fn npy_with_header(dict: &str, payload: &[u8]) -> Vec<u8> {
    let mut out = npy::header(dict);
    out.extend_from_slice(payload);
    out
}

#[test]
fn npy_bad_files_get_clear_errors() {
    let p = Path::new("bad.npy");
    let object =
        npy_with_header("{'descr': '|O', 'fortran_order': False, 'shape': (2, 6), }", &[0x80, 0x02, b'N', b'.']);
    let e = npy::read(p, &object).unwrap_err();
    assert!(e.message.contains("pickle") || e.message.contains("object"), "{e}");
    let structured =
        npy_with_header("{'descr': [('a', '<f8'), ('b', '<i4')], 'fortran_order': False, 'shape': (1,), }", &[0u8; 12]);
    assert!(npy::read(p, &structured).unwrap_err().message.contains("not a plain numeric"), "structured refused");
    let strings = npy_with_header("{'descr': '<U4', 'fortran_order': False, 'shape': (1,), }", &[0u8; 16]);
    assert!(npy::read(p, &strings).is_err());
    // Wrong shape for poses.
    let bytes = npy::write_f64(&[4, 3], &[0.0; 12], false, false, false);
    assert!(npy::read_matrix(p, &bytes, 6).unwrap_err().message.contains("expected N×6"));
    // Truncated, and a huge declared shape on a tiny file.
    let bytes = npy::write_f64(&[5, 6], &[1.0; 30], false, false, false);
    assert!(npy::read(p, &bytes[..bytes.len() - 3]).unwrap_err().message.contains("truncated"));
    let huge = npy_with_header("{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000, 6), }", &[0u8; 48]);
    take_largest();
    assert!(npy::read(p, &huge).unwrap_err().message.contains("truncated"));
    assert!(take_largest() <= ALLOCATION_BOUND);
    assert!(npy::read(p, b"not an npy file").is_err());
}

#[test]
fn kitti_bin_and_pose_files() {
    let p = Path::new("000000.bin");
    let c = cloud(20, true);
    let bytes = kitti::write_bin(&c);
    assert_eq!(kitti::read_bin(p, &bytes).unwrap(), c);
    let e = kitti::read_bin(p, &bytes[..bytes.len() - 5]).unwrap_err();
    assert!(e.message.contains("16-byte"), "{e}");
    let poses = "1 0 0 0 0 1 0 0 0 0 1 0\n0 -1 0 5 1 0 0 6 0 0 1 7\n";
    let ps = kitti::read_poses(Path::new("00.txt"), poses).unwrap();
    assert_eq!(ps[1].translation, [5.0, 6.0, 7.0]);
    assert_eq!(ps[1].apply([1.0, 0.0, 0.0]), [5.0, 7.0, 7.0]);
    let e = kitti::read_poses(Path::new("00.txt"), "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0\n").unwrap_err();
    assert_eq!(e.at, Some(Location::Line(2)));
    let calib = "P0: 1 2 3 4 5 6 7 8 9 10 11 12\nTr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n";
    let tr = kitti::read_calib_tr(Path::new("calib.txt"), calib).unwrap();
    assert_eq!(tr.apply([1.0, 0.0, 0.0]), [0.0, 0.0, 1.0], "velodyne x (forward) is camera z");
    assert!(kitti::read_calib_tr(Path::new("calib.txt"), "P0: 1\n").is_err());
}

/// A valid file of each format, to mutate.
fn seeds() -> Vec<Vec<u8>> {
    vec![
        pcd::write(&cloud(40, true), pcd::Encoding::Ascii),
        pcd::write(&cloud(40, true), pcd::Encoding::Binary),
        pcd::write(&cloud(40, true), pcd::Encoding::BinaryCompressed),
        mixed_layout(true).0,
        npy::write_f64(&[4, 6], &[0.5; 24], false, false, false),
        npy::write_f64(&[4, 6], &[0.5; 24], true, true, true),
        kitti::write_bin(&cloud(10, true)),
        b"timestamp,x,y,z,qx,qy,qz,qw\n0,1,2,3,0,0,0,1\n1,2,3,4,0,0,0.1,1\n".to_vec(),
        b"[toy]\nkind = \"toy\"\nseed = 3\nframes_per_visit = 4\n".to_vec(),
        b"[k]\nkind = \"kitti\"\nroot = \"/nonexistent\"\nsequences = [\"00\"]\nheight = 32\n[p]\nkind = \"image-pairs\"\nroot = \".\"\n".to_vec(),
    ]
}

/// Every reader on the same bytes: each returns a value or an error, never panics.
fn read_all(bytes: &[u8]) {
    let p = Path::new("fuzz");
    take_largest();
    let _ = pcd::read(p, bytes);
    let _ = npy::read(p, bytes);
    let _ = npy::read_matrix(p, bytes, 6);
    let _ = kitti::read_bin(p, bytes);
    let text = String::from_utf8_lossy(bytes);
    let _ = kitti::read_poses(p, &text);
    let _ = kitti::read_calib_tr(p, &text);
    let _ = poses::read_pose_csv(p, &text);
    let largest = take_largest();
    assert!(largest <= ALLOCATION_BOUND, "an allocation of {largest} bytes for a {}-byte input", bytes.len());
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("datasets.toml");
    std::fs::write(&f, bytes).unwrap();
    if let Ok(file) = lifelong_bench::datasets::DatasetsFile::load(&f) {
        for name in file.names() {
            let _ = file.open(name);
        }
    }
    let registry = lifelong_bench::registry::Registry::builtin();
    let _ = lifelong_bench::protocol::Protocol::parse(&text, &dir.path().join("p.toml"), &registry);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        read_all(&bytes);
    }

    #[test]
    fn mutated_valid_files_never_panic(
        which in 0usize..10,
        edits in proptest::collection::vec((any::<u16>(), any::<u8>(), 0u8..4), 1..8),
    ) {
        let mut b = seeds()[which].clone();
        for (pos, val, op) in edits {
            if b.is_empty() { break; }
            let i = pos as usize % b.len();
            match op {
                0 => b[i] = val,
                1 => b.truncate(i),
                2 => b.insert(i, val),
                _ => { b.remove(i); }
            }
        }
        read_all(&b);
    }
}
