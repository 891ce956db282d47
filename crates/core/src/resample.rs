//! Area-averaging resampling of one image plane, used to shrink frames and images.

/// Resamples a `h`×`w` row-major plane to `out_h`×`out_w` by area averaging: each output
/// pixel is the mean of the source area it covers, with fractional overlaps weighted.
/// Exact for integer ratios (a box filter); also correct for upsampling (replication).
pub fn area_resample(src: &[f32], h: usize, w: usize, out_h: usize, out_w: usize) -> Vec<f32> {
    assert_eq!(src.len(), h * w, "plane has {} values, expected {h}×{w}", src.len());
    let rows = axis_weights(h, out_h);
    let cols = axis_weights(w, out_w);
    // Separable: first along the width, then along the height.
    let mut tmp = vec![0.0f64; h * out_w];
    for y in 0..h {
        for (ox, taps) in cols.iter().enumerate() {
            tmp[y * out_w + ox] = taps.iter().map(|&(x, wt)| src[y * w + x] as f64 * wt).sum();
        }
    }
    let mut out = vec![0.0f32; out_h * out_w];
    for (oy, taps) in rows.iter().enumerate() {
        for ox in 0..out_w {
            out[oy * out_w + ox] = taps.iter().map(|&(y, wt)| tmp[y * out_w + ox] * wt).sum::<f64>() as f32;
        }
    }
    out
}

/// For each output index, the source indices it covers and their weights (summing to 1).
fn axis_weights(n: usize, out: usize) -> Vec<Vec<(usize, f64)>> {
    let scale = n as f64 / out as f64;
    (0..out)
        .map(|o| {
            let (a, b) = (o as f64 * scale, (o + 1) as f64 * scale);
            let mut taps = Vec::new();
            let mut i = a.floor() as usize;
            while (i as f64) < b && i < n {
                let overlap = (b.min(i as f64 + 1.0) - a.max(i as f64)).max(0.0);
                if overlap > 0.0 {
                    taps.push((i, overlap / scale));
                }
                i += 1;
            }
            taps
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_filter_by_two() {
        // 2×4 → 1×2: means of the 2×2 blocks [1,2,5,6] = 3.5 and [3,4,7,8] = 5.5.
        let src = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        assert_eq!(area_resample(&src, 2, 4, 1, 2), vec![3.5, 5.5]);
    }

    #[test]
    fn fractional_ratio_preserves_mean() {
        // 3 → 2 columns: [a, b, c] → [(a + b/2)/1.5, (b/2 + c)/1.5]; the mean is preserved.
        let src = [3.0, 6.0, 9.0];
        let out = area_resample(&src, 1, 3, 1, 2);
        assert!((out[0] - 4.0).abs() < 1e-6 && (out[1] - 8.0).abs() < 1e-6, "{out:?}");
    }

    #[test]
    fn upsampling_replicates() {
        assert_eq!(area_resample(&[1.0, 2.0], 1, 2, 1, 4), vec![1.0, 1.0, 2.0, 2.0]);
    }
}
