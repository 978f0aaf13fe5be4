//! The Lanczos-3 resizer the dataset readers prepare frames with: PIL's
//! two-pass 8-bit fixed-point algorithm (which mediapy calls upstream),
//! RGB8 frames in, RGB8 frames out.

/// Lanczos-3 kernel.
fn lanczos(x: f64) -> f64 {
    fn sinc(x: f64) -> f64 {
        if x == 0.0 {
            1.0
        } else {
            let px = std::f64::consts::PI * x;
            px.sin() / px
        }
    }
    if (-3.0..3.0).contains(&x) {
        sinc(x) * sinc(x / 3.0)
    } else {
        0.0
    }
}

const PRECISION_BITS: u32 = 32 - 8 - 2;

/// Fixed-point filter taps for resampling `input` samples to `output`:
/// (first input index, taps) per output sample, as PIL computes them.
fn taps(input: usize, output: usize) -> Vec<(usize, Vec<i64>)> {
    let scale = input as f64 / output as f64;
    let filterscale = scale.max(1.0);
    let support = 3.0 * filterscale;
    let mut out = Vec::with_capacity(output);
    for xx in 0..output {
        let center = (xx as f64 + 0.5) * scale;
        let ss = 1.0 / filterscale;
        let xmin = ((center - support + 0.5).floor().max(0.0)) as usize;
        let xmax = ((center + support + 0.5).floor() as usize).min(input);
        let mut w: Vec<f64> = (xmin..xmax)
            .map(|x| lanczos((x as f64 - center + 0.5) * ss))
            .collect();
        let total: f64 = w.iter().sum();
        if total != 0.0 {
            for k in &mut w {
                *k /= total;
            }
        }
        let fixed = w
            .iter()
            .map(|&k| {
                let s = k * (1i64 << PRECISION_BITS) as f64;
                if s < 0.0 {
                    (s - 0.5) as i64
                } else {
                    (s + 0.5) as i64
                }
            })
            .collect();
        out.push((xmin, fixed));
    }
    out
}

fn clip8(acc: i64) -> u8 {
    (acc >> PRECISION_BITS).clamp(0, 255) as u8
}

/// Resizes RGB8 frames (F, H, W, 3) to (F, oh, ow, 3): a horizontal then a
/// vertical Lanczos-3 pass in 8-bit fixed point, as PIL's `resize` (which
/// mediapy calls upstream). Not verified to be byte-identical to PIL.
pub(crate) fn resize_frames(
    frames: &[u8],
    count: usize,
    h: usize,
    w: usize,
    oh: usize,
    ow: usize,
) -> Vec<u8> {
    if (h, w) == (oh, ow) {
        return frames.to_vec();
    }
    let hx = taps(w, ow);
    let vy = taps(h, oh);
    let mut out = vec![0u8; count * oh * ow * 3];
    let mut mid = vec![0u8; h * ow * 3];
    let half = 1i64 << (PRECISION_BITS - 1);
    for f in 0..count {
        let src = &frames[f * h * w * 3..(f + 1) * h * w * 3];
        for y in 0..h {
            for (x, (start, k)) in hx.iter().enumerate() {
                for c in 0..3 {
                    let mut acc = half;
                    for (i, &kv) in k.iter().enumerate() {
                        acc += src[(y * w + start + i) * 3 + c] as i64 * kv;
                    }
                    mid[(y * ow + x) * 3 + c] = clip8(acc);
                }
            }
        }
        let dst = &mut out[f * oh * ow * 3..(f + 1) * oh * ow * 3];
        for (y, (start, k)) in vy.iter().enumerate() {
            for x in 0..ow {
                for c in 0..3 {
                    let mut acc = half;
                    for (i, &kv) in k.iter().enumerate() {
                        acc += mid[((start + i) * ow + x) * 3 + c] as i64 * kv;
                    }
                    dst[(y * ow + x) * 3 + c] = clip8(acc);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::resize_frames;

    #[test]
    fn resize_preserves_flat_images_and_downsamples() {
        let flat = vec![77u8; 2 * 6 * 8 * 3];
        assert!(resize_frames(&flat, 2, 6, 8, 12, 24)
            .iter()
            .all(|&x| x == 77));
        assert!(resize_frames(&flat, 2, 6, 8, 3, 4).iter().all(|&x| x == 77));
        // A horizontal ramp stays monotone after upsampling.
        let ramp: Vec<u8> = (0..6 * 8).flat_map(|i| [((i % 8) * 30) as u8; 3]).collect();
        let up = resize_frames(&ramp, 1, 6, 8, 6, 16);
        let row: Vec<u8> = (0..16).map(|x| up[x * 3]).collect();
        assert!(row[0] < row[8] && row[8] < row[15], "{row:?}");
    }
}
