//! CoHOG as the authors' code computes it (VPR-Bench, `VPR_Techniques/CoHOG_Python`:
//! `CoHOG.py` and the Cython HOG module `Hog_feature/hog.pyx` it imports), step by step.
//! Our reading of their code; every step names the OpenCV or scikit-image call it stands
//! for. `tests/fixtures/cohog/make_fixture.py` computes reference numbers with those very
//! libraries, and the tests compare.
//!
//! 1. **Grayscale** (`cv2.cvtColor(.., COLOR_BGR2GRAY)` of the 8-bit image): each channel
//!    quantized to 8 bits (`round(255 v)`), then OpenCV's fixed-point luma
//!    `(4899 R + 9617 G + 1868 B + 2¹³) >> 14` (0.299, 0.587, 0.114). A one-channel frame
//!    (a range image) is its own gray; other channel counts take the channel mean.
//! 2. **Resize** to 512 × 512 (`cv2.resize`, bilinear): pixel centres at half-integers,
//!    source coordinates clamped at the border, OpenCV's 11-bit fixed-point weights and
//!    integer rounding ([`resize_u8`]).
//! 3. **HOG** (`hog.pyx`): gamma `255 √(g / max g)`; 5 × 5 Sobel derivatives (`cv2.Sobel`,
//!    `ksize = 5`: [1 4 6 4 1] ⊗ [−1 −2 0 2 1], separable as OpenCV computes it, border
//!    reflected without repeating the edge pixel, OpenCV's default); magnitude `|0.5 gx + 0.5 gy|` (`cv2.addWeighted` then
//!    `abs`: not the Euclidean norm); angle `cv2.phase` in degrees, [0, 360); 8 signed bins
//!    of 45° whose centres are the multiples of 45°: an angle's magnitude is split between
//!    bin ⌊a / 45⌋ (weight 1 − (a mod 45) / 45) and the next one, cyclically; 16 × 16-px
//!    cells summed; blocks of 2 × 2 cells at a stride of one cell, concatenated (cell
//!    (i, j), (i, j+1), (i+1, j), (i+1, j+1)) and L2-normalized, a zero block left zero.
//!    The 31 × 31 = 961 blocks are the *regions*, row-major.
//! 4. **Entropy map**: the 512 × 512 gray resized to 100 × 100 (bilinear, 8 bits), rank
//!    entropy in bits over `disk(5)` (`skimage.filters.rank.entropy`: pixels outside the
//!    image not counted), resized back to 512 × 512 (bilinear, as floats).
//! 5. **Goodness** of region (a, b): the entropy summed over its 32 × 32 window divided by
//!    8 · 16 · 4 · 16 (its mean over 8 bits); 1 when ≥ ET = 0.4, else 0. Regions with a
//!    zero HOG block are not excluded and there is no fallback.
//! 6. **Score** (`conv_match_dotproduct`): for each query region the best dot product with
//!    any reference region, weighted by the query's goodness, summed and divided by the
//!    goodness sum.
//!
//! Measured against OpenCV 5.1 and scikit-image 0.26 on the fixture (two 64 × 64 RGB
//! images, `tests/fixtures/cohog/`): every one of the 961 goodness flags of both agrees,
//! the entropy-window means within 0.007, the HOG values within 0.008, the two cross
//! scores within 1e-5 (0.93064 vs 0.93064, 0.93644 vs 0.93645).
//!
//! Where we differ, and why:
//! - A query with no good region: the authors divide by zero (NaN); we score 0.
//! - `cv2.phase` uses a fast arctangent (OpenCV documents ≈ 0.3° accuracy); we use the
//!   exact `atan2`. `hog.pyx` holds the angle and magnitude of each pixel in single
//!   precision before binning; so do we.
//! - OpenCV's 8-bit bilinear resize is reproduced in its fixed-point arithmetic
//!   ([`resize_u8`]) but for its first and last four output rows, where ≈ 0.2 % of the
//!   pixels of the fixture's 64 → 512 upscale differ by one gray level.
//! - An image whose gray is 0 everywhere: the gamma divides by zero (NaN) in their code;
//!   its HOG here is zero.
use crate::data::Frame;

/// Side of the working image.
pub const SIZE: usize = 512;
/// HOG cell side, px.
pub const CELL: usize = 16;
/// Signed orientation bins.
pub const BINS: usize = 8;
/// Side of the copy the entropy map is computed on.
pub const ENTROPY_SIZE: usize = 100;
/// Disk radius of the rank entropy.
pub const ENTROPY_RADIUS: usize = 5;

fn quantize(v: f32) -> u32 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u32
}

/// Step 1: the 8-bit gray of a frame, OpenCV's `COLOR_BGR2GRAY` of its 8-bit image.
pub fn gray_u8(frame: &Frame) -> Vec<u8> {
    let s = frame.shape;
    let plane = s.height * s.width;
    let ch = |c: usize, i: usize| frame.data[c * plane + i];
    (0..plane)
        .map(|i| match s.channels {
            1 => quantize(ch(0, i)) as u8,
            3 => {
                ((4899 * quantize(ch(0, i)) + 9617 * quantize(ch(1, i)) + 1868 * quantize(ch(2, i)) + 8192) >> 14) as u8
            }
            n => quantize((0..n).map(|c| ch(c, i)).sum::<f32>() / n.max(1) as f32) as u8,
        })
        .collect()
}

/// OpenCV's bilinear taps along one axis (`resize`, `INTER_LINEAR`): for output pixel
/// `d`, the source coordinate `(d + 0.5) · src / dst − 0.5` in single precision, its floor
/// `s` and fraction `f`, clamped to the image (`f = 0` there); (s, s + 1, 1 − f, f).
fn linear_taps(src: usize, dst: usize) -> Vec<(usize, usize, f32, f32)> {
    let scale = 1.0 / (dst as f64 / src as f64);
    (0..dst)
        .map(|d| {
            let f = ((d as f64 + 0.5) * scale - 0.5) as f32;
            let mut s = f.floor();
            let mut t = f - s;
            if s < 0.0 {
                s = 0.0;
                t = 0.0;
            }
            let mut s = s as usize;
            if s + 1 >= src {
                s = src - 1;
                t = 0.0;
            }
            (s, (s + 1).min(src - 1), 1.0 - t, t)
        })
        .collect()
}

/// Steps 2 and 4 for an 8-bit image: `cv2.resize(.., INTER_LINEAR)` of an `h × w` image
/// to `dh × dw`, in OpenCV's fixed-point arithmetic: weights rounded to 11 bits, each row
/// interpolated exactly in integers, then the vertical pass of its vectorized kernel
/// (`((b₀ (h₀ >> 4)) >> 16 + (b₁ (h₁ >> 4)) >> 16 + 2) >> 2`). On the fixture's 64 → 512
/// upscale this is OpenCV's output but for 0.2 % of the pixels (the first and last four
/// rows, off by one level: another code path there); the 512 → 100 downscale is exact.
pub fn resize_u8(src: &[u8], h: usize, w: usize, dh: usize, dw: usize) -> Vec<u8> {
    let fixed = |v: f32| (v * 2048.0).round_ties_even() as i64;
    let (ty, tx) = (linear_taps(h, dh), linear_taps(w, dw));
    let rows: Vec<Vec<i64>> = (0..h)
        .map(|y| {
            tx.iter()
                .map(|&(x0, x1, a0, a1)| src[y * w + x0] as i64 * fixed(a0) + src[y * w + x1] as i64 * fixed(a1))
                .collect()
        })
        .collect();
    let mut out = Vec::with_capacity(dh * dw);
    for &(y0, y1, b0, b1) in &ty {
        let (b0, b1) = (fixed(b0), fixed(b1));
        for (h0, h1) in rows[y0].iter().zip(&rows[y1]) {
            let v = (((b0 * (h0 >> 4)) >> 16) + ((b1 * (h1 >> 4)) >> 16) + 2) >> 2;
            out.push(v.clamp(0, 255) as u8);
        }
    }
    out
}

/// Step 4's resize of the entropy map: `cv2.resize(.., INTER_LINEAR)` of a floating-point
/// image (single-precision taps, double-precision values).
pub fn resize_linear(src: &[f64], h: usize, w: usize, dh: usize, dw: usize) -> Vec<f64> {
    let (ty, tx) = (linear_taps(h, dh), linear_taps(w, dw));
    let mut out = Vec::with_capacity(dh * dw);
    for &(y0, y1, fy0, fy1) in &ty {
        for &(x0, x1, fx0, fx1) in &tx {
            let top = src[y0 * w + x0] * fx0 as f64 + src[y0 * w + x1] * fx1 as f64;
            let bottom = src[y1 * w + x0] * fx0 as f64 + src[y1 * w + x1] * fx1 as f64;
            out.push(top * fy0 as f64 + bottom * fy1 as f64);
        }
    }
    out
}

/// OpenCV's default border (`BORDER_REFLECT_101`): −1 → 1, n → n − 2.
fn reflect101(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let mut i = i;
    while i < 0 || i >= n {
        i = if i < 0 { -i } else { 2 * (n - 1) - i };
    }
    i as usize
}

/// 5 × 5 Sobel derivatives (`cv2.Sobel(img, CV_64F, 1, 0, ksize=5)` and `(0, 1)`):
/// separable, as OpenCV computes them: a row pass (the 5 taps summed left to right), then a
/// column pass exploiting the kernel's symmetry (smoothing: 6 c + 4 (c₋₁ + c₁) + (c₋₂ + c₂);
/// derivative: 2 (c₁ − c₋₁) + (c₂ − c₋₂)), so that an image varying along one axis has an
/// exactly zero derivative along the other. x-derivative: [−1 −2 0 2 1] along rows,
/// [1 4 6 4 1] along columns; y-derivative the other way round.
pub fn sobel5(img: &[f64], h: usize, w: usize) -> (Vec<f64>, Vec<f64>) {
    const SMOOTH: [f64; 5] = [1.0, 4.0, 6.0, 4.0, 1.0];
    const DERIV: [f64; 5] = [-1.0, -2.0, 0.0, 2.0, 1.0];
    let row_pass = |k: &[f64; 5]| -> Vec<f64> {
        let mut out = vec![0.0; h * w];
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for (j, kj) in k.iter().enumerate() {
                    s += kj * img[y * w + reflect101(x as isize + j as isize - 2, w)];
                }
                out[y * w + x] = s;
            }
        }
        out
    };
    let column_pass = |r: &[f64], derivative: bool| -> Vec<f64> {
        let at = |y: isize, x: usize| r[reflect101(y, h) * w + x];
        let mut out = vec![0.0; h * w];
        for y in 0..h as isize {
            for x in 0..w {
                out[y as usize * w + x] = if derivative {
                    2.0 * (at(y + 1, x) - at(y - 1, x)) + (at(y + 2, x) - at(y - 2, x))
                } else {
                    6.0 * at(y, x) + 4.0 * (at(y + 1, x) + at(y - 1, x)) + (at(y + 2, x) + at(y - 2, x))
                };
            }
        }
        out
    };
    (column_pass(&row_pass(&DERIV), false), column_pass(&row_pass(&SMOOTH), true))
}

/// `hog.pyx`'s `get_closest_bins` and the linear split: (bin, weight) pairs of an angle in
/// degrees.
pub fn bin_split(angle: f32, bins: usize) -> [(usize, f32); 2] {
    let unit = (360 / bins) as f32;
    let idx = (angle / unit) as usize;
    let m = angle % unit;
    let (lo, hi) = if idx >= bins { (bins - 1, 0) } else { (idx, (idx + 1) % bins) };
    [(lo, 1.0 - m / unit), (hi, m / unit)]
}

/// Step 3: the regions' HOG blocks of a `size × size` 8-bit gray image (row-major blocks
/// of `4 · bins` values).
pub fn hog(gray: &[u8], size: usize, cell: usize, bins: usize) -> Vec<f32> {
    let max = gray.iter().copied().max().unwrap_or(0) as f64;
    let img: Vec<f64> = gray.iter().map(|&g| if max > 0.0 { (g as f64 / max).sqrt() * 255.0 } else { 0.0 }).collect();
    let (gx, gy) = sobel5(&img, size, size);
    let n = size / cell;
    let mut cells = vec![0.0f64; n * n * bins];
    for y in 0..size {
        for x in 0..size {
            let i = y * size + x;
            let mag = (0.5 * gx[i] + 0.5 * gy[i]).abs() as f32;
            let mut ang = gy[i].atan2(gx[i]).to_degrees();
            if ang < 0.0 {
                ang += 360.0;
            }
            let c = ((y / cell) * n + x / cell) * bins;
            for (b, wgt) in bin_split(ang as f32, bins) {
                cells[c + b] += (mag * wgt) as f64;
            }
        }
    }
    let side = n - 1;
    let mut out = Vec::with_capacity(side * side * 4 * bins);
    for i in 0..side {
        for j in 0..side {
            let start = out.len();
            for (ci, cj) in [(i, j), (i, j + 1), (i + 1, j), (i + 1, j + 1)] {
                out.extend(cells[(ci * n + cj) * bins..(ci * n + cj + 1) * bins].iter().map(|&v| v as f32));
            }
            let norm = out[start..].iter().map(|&v| v as f64 * v as f64).sum::<f64>().sqrt();
            if norm != 0.0 {
                out[start..].iter_mut().for_each(|v| *v = (*v as f64 / norm) as f32);
            }
        }
    }
    out
}

/// Steps 4–5: each region's mean entropy over 8 bits (its goodness before the threshold).
pub fn entropy_window_means(gray: &[u8], size: usize, cell: usize) -> Vec<f64> {
    let small = resize_u8(gray, size, size, ENTROPY_SIZE, ENTROPY_SIZE);
    let ent: Vec<f64> =
        super::rank_entropy(&small, ENTROPY_SIZE, ENTROPY_SIZE, ENTROPY_RADIUS).into_iter().map(|v| v as f64).collect();
    let ent = resize_linear(&ent, ENTROPY_SIZE, ENTROPY_SIZE, size, size);
    let side = size / cell - 1;
    let mut means = Vec::with_capacity(side * side);
    for a in 0..side {
        for b in 0..side {
            let mut sum = 0.0;
            for y in a * cell..(a + 2) * cell {
                sum += ent[y * size + b * cell..y * size + (b + 2) * cell].iter().sum::<f64>();
            }
            means.push(sum / (8 * cell * 4 * cell) as f64);
        }
    }
    means
}

/// The whole descriptor row of a frame: the 961 regions' HOG blocks, then one 0/1
/// goodness flag per region (threshold `et`).
pub fn describe(frame: &Frame, et: f32) -> Vec<f32> {
    let s = frame.shape;
    let gray = gray_u8(frame);
    let gray = resize_u8(&gray, s.height, s.width, SIZE, SIZE);
    let mut row = hog(&gray, SIZE, CELL, BINS);
    row.extend(entropy_window_means(&gray, SIZE, CELL).into_iter().map(|m| if m >= et as f64 { 1.0 } else { 0.0 }));
    row
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::FrameShape;

    fn frame(channels: usize, h: usize, w: usize, data: Vec<f32>) -> Frame {
        crate::data::test_frame(FrameShape { channels, height: h, width: w }, data)
    }

    #[test]
    fn gray_is_opencv_fixed_point_luma_of_the_8_bit_channels() {
        // (1, 0.5, 0) → (255, 128, 0): (4899·255 + 9617·128 + 8192) >> 14 = 151
        // (0.299·255 + 0.587·128 = 151.4).
        assert_eq!(gray_u8(&frame(3, 1, 1, vec![1.0, 0.5, 0.0])), vec![151]);
        // White stays 255, a range image is its own gray.
        assert_eq!(gray_u8(&frame(3, 1, 1, vec![1.0, 1.0, 1.0])), vec![255]);
        assert_eq!(gray_u8(&frame(1, 1, 2, vec![0.2, 1.5])), vec![51, 255]);
    }

    #[test]
    fn bilinear_resize_has_half_pixel_centres_and_clamped_borders() {
        // 2 → 4: source x = (d + 0.5)/2 − 0.5 = −0.25, 0.25, 0.75, 1.25 → clamped 0, 2.5,
        // 7.5, clamped 10.
        assert_eq!(resize_linear(&[0.0, 10.0], 1, 2, 1, 4), vec![0.0, 2.5, 7.5, 10.0]);
        // 4 → 2: x = 0.5, 2.5 → 5, 25.
        assert_eq!(resize_linear(&[0.0, 10.0, 20.0, 30.0], 1, 4, 1, 2), vec![5.0, 25.0]);
        // Both axes: 2 × 2 → 1 × 1 samples the centre.
        assert_eq!(resize_linear(&[0.0, 10.0, 20.0, 30.0], 2, 2, 1, 1), vec![15.0]);
    }

    #[test]
    fn the_8_bit_resize_follows_opencvs_fixed_point_values() {
        // Values printed by OpenCV 5.1 (`cv2.resize`, INTER_LINEAR): [0, 255] → 16 columns
        // gives 0 0 0 0 16 48 80 112 143 175 207 239 255 255 255 255 (255 · 0.0625 = 15.9 →
        // 16, 255 · 0.5625 = 143.4 → 143: rounding), and [[0, 100], [200, 255]] → 16 × 16
        // holds 54 66 78 / 78 89 100 / 103 113 123 at rows and columns 5–7 (exact bilinear
        // at (5, 5): 54.67, which OpenCV's vectorized pass truncates to 54).
        let row = resize_u8(&[0, 255], 1, 2, 1, 16);
        assert_eq!(row, vec![0, 0, 0, 0, 16, 48, 80, 112, 143, 175, 207, 239, 255, 255, 255, 255]);
        let m = resize_u8(&[0, 100, 200, 255], 2, 2, 16, 16);
        let block: Vec<u8> = (5..8).flat_map(|y| (5..8).map(move |x| (y, x))).map(|(y, x)| m[y * 16 + x]).collect();
        assert_eq!(block, vec![54, 66, 78, 78, 89, 100, 103, 113, 123]);
    }

    #[test]
    fn sobel5_of_a_ramp_by_hand() {
        // img(y, x) = x on 6 × 8. Interior: gx = (1+4+6+4+1) · Σ_j d_j (j − 2) = 16 · 8 = 128.
        // x = 0 reflects to the values 2, 1, 0, 1, 2: gx = 0; x = 1 sees 1, 0, 1, 2, 3: gx =
        // 16 · (−1 + 0 + 0 + 4 + 3) = 96. A function of x alone has gy = 0.
        let (h, w) = (6, 8);
        let img: Vec<f64> = (0..h * w).map(|i| (i % w) as f64).collect();
        let (gx, gy) = sobel5(&img, h, w);
        for y in 0..h {
            assert_eq!(gx[y * w], 0.0);
            assert_eq!(gx[y * w + 1], 96.0);
            for x in 2..w - 2 {
                assert_eq!(gx[y * w + x], 128.0);
            }
        }
        assert!(gy.iter().all(|&v| v == 0.0));
        assert_eq!(reflect101(-1, 5), 1);
        assert_eq!(reflect101(-2, 5), 2);
        assert_eq!(reflect101(5, 5), 3);
        assert_eq!(reflect101(6, 5), 2);
    }

    #[test]
    fn the_magnitude_is_split_between_the_two_nearest_bin_angles() {
        assert_eq!(bin_split(0.0, 8), [(0, 1.0), (1, 0.0)]);
        assert_eq!(bin_split(22.5, 8), [(0, 0.5), (1, 0.5)]);
        assert_eq!(bin_split(90.0, 8), [(2, 1.0), (3, 0.0)]);
        let [(a, wa), (b, wb)] = bin_split(350.0, 8);
        assert_eq!((a, b), (7, 0));
        assert!((wa - 10.0 / 45.0).abs() < 1e-6 && (wb - 35.0 / 45.0).abs() < 1e-6);
        assert_eq!(bin_split(360.0, 8), [(7, 1.0), (0, 0.0)]);
    }

    /// The 1-D 5-tap derivative of row `r` at `x` with the reflected border, times 16:
    /// the Sobel x-derivative of an image that varies along x only.
    fn sobel_x_of_row(r: &[f64], x: usize) -> f64 {
        let d = [-1.0, -2.0, 0.0, 2.0, 1.0];
        (0..5).map(|j| d[j] * r[reflect101(x as isize + j as isize - 2, r.len())]).sum::<f64>() * 16.0
    }

    #[test]
    fn a_two_by_two_cell_image_with_a_known_gradient_by_hand() {
        // 32 × 32 (one region of 2 × 2 cells of 16 px). Gray rising along x: every gradient
        // points at 0°, all of a cell's magnitude |0.5 gx| goes to bin 0; the rows are equal,
        // so the block is (A, B, A, B) at indices 0, 8, 16, 24, normalized.
        let (n, cell) = (32, 16);
        let row_gray: Vec<u8> = (0..n).map(|x| (40 + 6 * x) as u8).collect();
        let gray: Vec<u8> = (0..n * n).map(|i| row_gray[i % n]).collect();
        let max = *row_gray.iter().max().unwrap() as f64;
        let row: Vec<f64> = row_gray.iter().map(|&g| (g as f64 / max).sqrt() * 255.0).collect();
        let cell_sum = |x0: usize| -> f64 {
            (x0..x0 + cell).map(|x| (0.5 * sobel_x_of_row(&row, x)).abs() as f32 as f64).sum::<f64>() * cell as f64
        };
        let (a, b) = (cell_sum(0), cell_sum(16));
        let norm = (2.0 * a * a + 2.0 * b * b).sqrt();
        let block = hog(&gray, n, cell, 8);
        assert_eq!(block.len(), 32);
        for (i, v) in block.iter().enumerate() {
            let want = match i {
                0 | 16 => a / norm,
                8 | 24 => b / norm,
                _ => 0.0,
            };
            assert!((*v as f64 - want).abs() < 1e-5, "index {i}: {v} vs {want}");
        }
        // The transpose (rising downwards) points at 90°: bin 2 of every cell. (Its row
        // pass leaves residuals of ≈ 1e-13 in gx, as OpenCV's does: other bins get ≈ 0.)
        let t: Vec<u8> = (0..n * n).map(|i| row_gray[i / n]).collect();
        let bt = hog(&t, n, cell, 8);
        for (i, v) in bt.iter().enumerate() {
            if i % 8 == 2 {
                assert!(*v > 0.3, "index {i}: {v}");
            } else {
                assert!(v.abs() < 1e-9, "index {i}: {v}");
            }
        }
        // A constant image has no gradient: a zero block, not NaN.
        assert!(hog(&vec![200u8; n * n], n, cell, 8).iter().all(|&v| v == 0.0));
    }

    #[test]
    fn entropy_maps_of_a_constant_and_of_a_two_level_image() {
        // Constant: no region has entropy.
        assert!(entropy_window_means(&vec![90u8; SIZE * SIZE], SIZE, CELL).iter().all(|&m| m == 0.0));
        // A 0/255 checkerboard under disk(5) (81 pixels): 37 of them have the centre's
        // parity (rows 0, ±1, …, ±5 of the disk hold 5, 4, 5, 4, 3, 0 of them), 44 the
        // other: H = −(37/81 log2 37/81 + 44/81 log2 44/81).
        let img: Vec<u8> = (0..21 * 21).map(|i| if (i / 21 + i % 21) % 2 == 0 { 0 } else { 255 }).collect();
        let e = super::super::rank_entropy(&img, 21, 21, 5);
        let (p, q) = (37.0f64 / 81.0, 44.0f64 / 81.0);
        let want = -(p * p.log2() + q * q.log2());
        assert!((e[10 * 21 + 10] as f64 - want).abs() < 1e-6, "{} vs {want}", e[10 * 21 + 10]);
    }

    #[derive(serde::Deserialize)]
    struct Expected {
        a: Image,
        b: Image,
        score_a_b: f64,
        score_b_a: f64,
        score_a_a: f64,
    }

    #[derive(serde::Deserialize)]
    struct Image {
        gray512_sum: i64,
        gray512_samples: Vec<i64>,
        entropy_window_means: Vec<f64>,
        good: String,
        hog_sampled: std::collections::BTreeMap<String, Vec<f64>>,
    }

    fn fixture_dir() -> std::path::PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/cohog")
    }

    fn load(name: &str) -> Frame {
        let img = image::open(fixture_dir().join(name)).unwrap().to_rgb8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        let raw = img.as_raw();
        let data = (0..3).flat_map(|c| (0..h * w).map(move |i| raw[3 * i + c] as f32 / 255.0)).collect();
        frame(3, h, w, data)
    }

    fn score(q: &[f32], r: &[f32]) -> f64 {
        let (n, d) = (961, 32);
        let (mut sum, mut count) = (0.0f64, 0.0f64);
        for i in (0..n).filter(|&i| q[n * d + i] > 0.0) {
            let best = (0..n)
                .map(|j| (0..d).map(|k| q[i * d + k] as f64 * r[j * d + k] as f64).sum::<f64>())
                .fold(f64::NEG_INFINITY, f64::max);
            sum += best;
            count += 1.0;
        }
        sum / count
    }

    #[test]
    fn the_whole_descriptor_matches_opencv_and_skimage_on_the_fixture() {
        let text = std::fs::read_to_string(fixture_dir().join("expected.json")).unwrap();
        let want: Expected = serde_json::from_str(&text).unwrap();
        let mut rows = Vec::new();
        for (name, exp) in [("a.png", &want.a), ("b.png", &want.b)] {
            let f = load(name);
            let gray = resize_u8(&gray_u8(&f), 64, 64, SIZE, SIZE);
            // OpenCV's fixed-point weights: a gray level may differ by one.
            let sum: i64 = gray.iter().map(|&g| g as i64).sum();
            assert!(
                (sum - exp.gray512_sum).abs() as f64 <= 0.05 * (SIZE * SIZE) as f64,
                "{name}: {sum} vs {}",
                exp.gray512_sum
            );
            for (&(y, x), &g) in
                [(0, 0), (100, 37), (255, 256), (511, 511), (300, 450)].iter().zip(&exp.gray512_samples)
            {
                assert!((gray[y * SIZE + x] as i64 - g).abs() <= 1, "{name} gray at {y},{x}");
            }
            let means = entropy_window_means(&gray, SIZE, CELL);
            let worst = means.iter().zip(&exp.entropy_window_means).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(worst < 0.01, "{name}: entropy window means differ by up to {worst}");
            let row = describe(&f, 0.4);
            let flags = &row[961 * 32..];
            let agree = flags.iter().zip(exp.good.chars()).filter(|(&g, c)| (g > 0.0) == (*c == '1')).count();
            assert!(agree >= 955, "{name}: {agree} of 961 goodness flags agree");
            for (i, v) in &exp.hog_sampled {
                let i: usize = i.parse().unwrap();
                for (k, w) in v.iter().enumerate() {
                    let got = row[i * 32 + k] as f64;
                    assert!((got - w).abs() < 0.02, "{name}: region {i} value {k}: {got} vs {w}");
                }
            }
            rows.push(row);
        }
        let (a, b) = (&rows[0], &rows[1]);
        assert!((score(a, a) - want.score_a_a).abs() < 1e-6);
        assert!((score(a, b) - want.score_a_b).abs() < 1e-4, "{} vs {}", score(a, b), want.score_a_b);
        assert!((score(b, a) - want.score_b_a).abs() < 1e-4, "{} vs {}", score(b, a), want.score_b_a);
    }
}
