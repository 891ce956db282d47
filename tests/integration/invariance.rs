//! Yaw invariance (circular column shifts) of `row-fft`, `sh-spectrum` and the GPL
//! descriptor, and sanity of `raw`.
use lifelong_bench::data::{Frame, FrameShape};
use lifelong_bench::method::BuildCtx;
use lifelong_bench::registry::Registry;
use proptest::prelude::*;

fn frame(shape: FrameShape, data: Vec<f32>) -> Frame {
    lifelong_bench::data::test_frame(shape, data)
}

/// Circular shift of every row by `s` columns.
fn shift_columns(f: &Frame, s: usize) -> Frame {
    let sh = f.shape;
    let mut data = vec![0.0; f.data.len()];
    for c in 0..sh.channels {
        for y in 0..sh.height {
            for x in 0..sh.width {
                data[(c * sh.height + y) * sh.width + (x + s) % sh.width] = f.at(c, y, x);
            }
        }
    }
    frame(sh, data)
}

fn describe(method: &str, params: &str, f: &[Frame]) -> Vec<f32> {
    let reg = Registry::builtin();
    let table: toml::Table = toml::from_str(params).unwrap();
    let l = reg.get(method).unwrap().build(&table, &BuildCtx { seed: 0, shape: f[0].shape }).unwrap();
    l.describe(f).unwrap().data
}

const SHAPE: FrameShape = FrameShape { channels: 3, height: 16, width: 32 };

proptest! {
    #[test]
    fn row_fft_is_invariant_to_circular_column_shifts(
        data in proptest::collection::vec(0.0f32..1.0, SHAPE.len()),
        s in 1usize..32,
        drop_dc in any::<bool>(),
    ) {
        let f = frame(SHAPE, data);
        let params = format!("rows = 8\nharmonics = 12\ndrop_dc = {drop_dc}");
        let a = describe("row-fft", &params, std::slice::from_ref(&f));
        let b = describe("row-fft", &params, &[shift_columns(&f, s)]);
        for (x, y) in a.iter().zip(&b) {
            prop_assert!((x - y).abs() < 1e-5, "{x} vs {y} after a shift of {s} columns");
        }
    }
}

#[test]
fn row_fft_distinguishes_images_that_are_not_shifts() {
    // Same column multiset but rows permuted: magnitudes per row differ.
    let mut data = vec![0.0f32; SHAPE.len()];
    for (i, v) in data.iter_mut().enumerate() {
        *v = ((i * 37) % 101) as f32 / 100.0;
    }
    let f = frame(SHAPE, data.clone());
    let mut flipped = data;
    flipped.reverse();
    let a = describe("row-fft", "", &[f]);
    let b = describe("row-fft", "", &[frame(SHAPE, flipped)]);
    let cos: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    assert!(cos < 0.9999, "different images must not give the same descriptor (cos {cos})");
}

#[test]
fn raw_is_not_shift_invariant_but_is_the_downsampled_image() {
    // A 1-channel 2×4 image with one bright column block; raw 1×2 = the two half means.
    let shape = FrameShape { channels: 1, height: 2, width: 4 };
    let f = frame(shape, vec![1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0]);
    let d = describe("raw", "height = 1\nwidth = 2", std::slice::from_ref(&f));
    assert_eq!(d, vec![1.0, 0.0]);
    let shifted = describe("raw", "height = 1\nwidth = 2", &[shift_columns(&f, 2)]);
    assert_eq!(shifted, vec![0.0, 1.0]);
}

const SQUARE: FrameShape = FrameShape { channels: 3, height: 16, width: 16 };

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn sh_spectrum_is_invariant_to_circular_column_shifts(
        data in proptest::collection::vec(0.0f32..1.0, SQUARE.len()),
        s in 1usize..16,
        log in any::<bool>(),
    ) {
        let f = frame(SQUARE, data);
        let params = format!("log = {log}");
        let a = describe("sh-spectrum", &params, std::slice::from_ref(&f));
        let b = describe("sh-spectrum", &params, &[shift_columns(&f, s)]);
        prop_assert_eq!(a.len(), 3 * 8);
        for (x, y) in a.iter().zip(&b) {
            prop_assert!((x - y).abs() < 1e-4, "{x} vs {y} after a shift of {s} columns");
        }
    }

    /// E (circular padding, total stride 4), the spherical convolution (equivariant to
    /// column shifts of its grid) and NetVLAD (a sum over positions): the GPL descriptor of
    /// the untrained network is invariant to shifts by multiples of 4 columns.
    #[test]
    fn gpl_descriptor_is_invariant_to_shifts_by_multiples_of_the_stride(
        data in proptest::collection::vec(0.0f32..1.0, FrameShape { channels: 3, height: 32, width: 32 }.len()),
        s in 1usize..8,
    ) {
        let shape = FrameShape { channels: 3, height: 32, width: 32 };
        let f = frame(shape, data);
        for method in ["finetune", "netvlad"] {
            let a = describe(method, "", std::slice::from_ref(&f));
            let b = describe(method, "", &[shift_columns(&f, 4 * s)]);
            for (x, y) in a.iter().zip(&b) {
                prop_assert!((x - y).abs() < 1e-4, "{method}: {x} vs {y} after a shift of {} columns", 4 * s);
            }
        }
    }
}

#[test]
fn sh_spectrum_distinguishes_images_that_are_not_rotations() {
    // A bright patch on a textured background against a copy with every third value
    // inverted: not a rotation of it, so the per-degree energies must differ.
    let mut data = vec![0.0f32; SQUARE.len()];
    for (i, v) in data.iter_mut().enumerate() {
        let (r, c) = ((i / 16) % 16, i % 16);
        *v = if r < 4 && c < 8 { 1.0 } else { 0.1 * ((i * 7) % 5) as f32 };
    }
    let f = frame(SQUARE, data.clone());
    let mut other = data;
    for v in other.iter_mut().step_by(3) {
        *v = 1.0 - *v;
    }
    let a = describe("sh-spectrum", "", &[f]);
    let b = describe("sh-spectrum", "", &[frame(SQUARE, other)]);
    let cos: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    assert!(cos < 0.999, "different images must not give the same descriptor (cos {cos})");
}
