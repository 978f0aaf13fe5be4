//! Property tests: random shapes, strides and coordinates for the GEMM,
//! strided attention and bilinear sampling, each at every SIMD level this
//! CPU has, against the scalar references. The fixed-shape tests
//! (`tile_edges.rs`, `every_level.rs`) pin the edges; these look between
//! and around them. (Not under Miri: far too slow there, and proptest is
//! not built for it; `small_shapes.rs` is the Miri run.)
#![cfg(not(miri))]

mod common;

use common::{assert_close, values};
use proptest::prelude::*;

use mvtap_kernels::activation::{activate_scalar, Activation};
use mvtap_kernels::attention::{attention, attention_scalar, AttnArgs, Seqs};
use mvtap_kernels::consts::{KC, MAX_LANES, MC, MR, PANEL};
use mvtap_kernels::gemm::{gemm, linear_scalar, Epilogue, PackedB, Precision, RowMajor};
use mvtap_kernels::sample::{bilinear_hwc, bilinear_hwc_scalar, Padding};
use mvtap_kernels::simd::{available, with_level};

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 64,
        ..ProptestConfig::default()
    }
}

fn activation() -> impl Strategy<Value = Activation> {
    prop_oneof![
        Just(Activation::None),
        Just(Activation::Relu),
        Just(Activation::GeluTanh),
        Just(Activation::GeluErf),
    ]
}

proptest! {
    #![proptest_config(config())]

    /// Any shape up to past a task, two K blocks and two panels, with a
    /// row stride wider than the output and every epilogue.
    #[test]
    fn gemm_matches_the_reference(
        m in 0..=MC + MR + 1,
        k in 0..=2 * KC + 1,
        n in 0..=2 * PANEL + 1,
        pad in 0usize..4,
        with_bias: bool,
        act in activation(),
        accumulate: bool,
        seed in 0u64..1000,
    ) {
        let act = if accumulate { Activation::None } else { act };
        let x = values(m * k, seed);
        let w = values(n * k, seed + 1);
        let bias = values(n, seed + 2);
        let b = with_bias.then_some(&bias[..]);
        let ldc = n + pad;
        let len = if m == 0 { 0 } else { (m - 1) * ldc + n };
        let old = values(len, seed + 3);
        let packed = PackedB::from_weight(&w, n, k);
        let mut want = vec![0.0; m * n];
        linear_scalar(&x, &w, b, &mut want, m, k, n);
        activate_scalar(&mut want, act);
        for level in available() {
            let mut out = old.clone();
            with_level(level, || {
                let epi = Epilogue { bias: b, act, accumulate };
                gemm(&RowMajor::new(&x, m, k, k), &packed, &mut out, ldc, epi, Precision::Exact);
            });
            for i in 0..m {
                for j in 0..ldc.min(len - i * ldc) {
                    let (got, before) = (out[i * ldc + j], old[i * ldc + j]);
                    if j >= n {
                        prop_assert_eq!(got, before, "{} wrote padding ({}, {})", level.name(), i, j);
                        continue;
                    }
                    let e = want[i * n + j] + if accumulate { before } else { 0.0 };
                    prop_assert!(
                        (got - e).abs() <= 1e-4 * (1.0 + e.abs()),
                        "{} {}x{}x{} ({}, {}): {} vs {}", level.name(), m, k, n, i, j, got, e
                    );
                }
            }
        }
    }

    /// Attention over sequences laid out in any axis order of a
    /// `[outer][inner][len]` token tensor (so every stride pattern the
    /// model uses, and others), with offsets, padded row strides, keys
    /// before or after values and head widths around the vector width.
    #[test]
    fn attention_matches_the_reference_on_any_strides(
        outer in 1usize..4,
        inner in 1usize..4,
        q_len in 1usize..6,
        kv_len in 1usize..6,
        q_order in 0usize..6,
        kv_order in 0usize..6,
        q_offset in 0usize..3,
        kv_offset in 0usize..3,
        heads in 1usize..4,
        head_dim in 1usize..=MAX_LANES + 2,
        pad in 0usize..3,
        keys_first: bool,
        seed in 0u64..1000,
    ) {
        let hd = heads * head_dim;
        let (q_seqs, q_rows) = layout(outer, inner, q_len, q_order, q_offset);
        let (kv_seqs, kv_rows) = layout(outer, inner, kv_len, kv_order, kv_offset);
        let (q_ld, kv_ld, out_ld) = (hd + pad, 2 * hd + pad, hd + 2 * pad);
        let (k_col, v_col) = if keys_first { (pad, pad + hd) } else { (hd + pad, 0) };
        let q = values(q_rows * q_ld, seed);
        let kv: Vec<f32> = values(kv_rows * kv_ld, seed + 1).iter().map(|v| 2.0 * v).collect();
        let args = AttnArgs {
            q: &q,
            q_ld,
            kv: &kv,
            kv_ld,
            k_col,
            v_col,
            heads,
            head_dim,
            q_seqs,
            kv_seqs,
        };
        let mut want = vec![5.0; q_rows * out_ld];
        attention_scalar(&args, &mut want, out_ld);
        for level in available() {
            let mut got = vec![5.0; q_rows * out_ld];
            with_level(level, || attention(&args, &mut got, out_ld));
            assert_close(&format!("{} attention {:?} / {:?}", level.name(), q_seqs, kv_seqs), &got, &want, 1e-5);
        }
    }

    /// Bilinear samples anywhere in and around maps of any size (size-1
    /// axes included) and channel counts around the vector widths.
    #[test]
    fn sampling_matches_the_reference(
        h in 1usize..7,
        w in 1usize..7,
        c in 1usize..=2 * MAX_LANES + 1,
        fx in -0.4f32..1.4,
        fy in -0.4f32..1.4,
        zeros: bool,
        seed in 0u64..1000,
    ) {
        let map = values(h * w * c, seed);
        let (x, y) = (fx * w as f32, fy * h as f32);
        let padding = if zeros { Padding::Zeros } else { Padding::Border };
        let mut want = vec![0.0; c];
        bilinear_hwc_scalar(&map, h, w, c, x, y, padding, &mut want);
        for level in available() {
            let mut got = vec![f32::NAN; c];
            with_level(level, || bilinear_hwc(&map, h, w, c, x, y, padding, &mut got));
            assert_close(&format!("{} sample {h}x{w}x{c} at ({x}, {y}) {padding:?}", level.name()), &got, &want, 1e-6);
        }
    }
}

/// Sequences over the `len` axis of a `[outer][inner][len]` tensor whose
/// axes lie in memory in the order `order` (one of the six permutations),
/// after `offset` unused rows; with the rows the tensor spans.
fn layout(outer: usize, inner: usize, len: usize, order: usize, offset: usize) -> (Seqs, usize) {
    const ORDERS: [[usize; 3]; 6] = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let dims = [outer, inner, len];
    // Row-major strides of the axes in memory order.
    let mem = ORDERS[order];
    let mut stride = [0usize; 3];
    let mut s = 1;
    for &axis in mem.iter().rev() {
        stride[axis] = s;
        s *= dims[axis];
    }
    let seqs = Seqs {
        count: outer * inner,
        len,
        inner,
        outer_stride: stride[0],
        inner_stride: stride[1],
        offset,
        step: stride[2],
    };
    (seqs, offset + outer * inner * len)
}
