//! The portable `Isa`'s methods that the relaxed-SIMD build replaces
//! (`fma`, `pow2i`, `select_lt`: `kernels/src/simd/portable.rs`) against
//! scalar arithmetic, lane by lane, on lengths from the lane count (0, 1,
//! L - 1, L, L + 1, 2L + 1 and a long one): whole vectors and the
//! zero-padded tail (`load_partial` / `store_partial`) as the kernels run
//! them.

use mvtap_kernels::consts::edges;
use mvtap_kernels::simd::{Isa, Portable};

use crate::common::values;

type F = <Portable as Isa>::F;
const L: usize = Portable::LANES;
const RELAXED: bool = cfg!(all(target_arch = "wasm32", target_feature = "relaxed-simd"));

/// The lengths every test walks.
fn lengths() -> Vec<usize> {
    let mut n = edges(L);
    n.push(64 * L + 3);
    n
}

/// `op` over `xs` lane-wise, vector by vector, the tail zero-padded.
fn lanewise<const K: usize>(xs: [&[f32]; K], op: impl Fn(Portable, [F; K]) -> F) -> Vec<f32> {
    let s = Portable::new();
    let n = xs[0].len();
    let mut out = vec![0f32; n];
    let mut i = 0;
    while i < n {
        let end = (i + L).min(n);
        let v = op(s, xs.map(|x| s.load_partial(&x[i..end])));
        if end - i == L {
            s.store(&mut out[i..end], v);
        } else {
            s.store_partial(&mut out[i..end], v);
        }
        i = end;
    }
    out
}

#[test]
fn fma_is_a_times_b_plus_c_fused_everywhere_or_nowhere() {
    // Without relaxed SIMD the portable fma is `wide`'s mul_add: fused only
    // where the build has an FMA instruction (never on wasm simd128).
    let plain_fused = cfg!(target_feature = "fma");
    let (mut fused, mut unfused) = (0usize, 0usize);
    for n in lengths() {
        let (a, b, c) = (values(n, 11), values(n, 12), values(n, 13));
        let got = lanewise([&a, &b, &c], |s, [a, b, c]| s.fma(a, b, c));
        for i in 0..n {
            let f = a[i].mul_add(b[i], c[i]);
            let u = a[i] * b[i] + c[i];
            let g = got[i];
            assert!(
                g.to_bits() == f.to_bits() || g.to_bits() == u.to_bits(),
                "fma n={n} lane {i}: {} * {} + {} gave {g}, fused {f}, unfused {u}",
                a[i],
                b[i],
                c[i]
            );
            if f.to_bits() != u.to_bits() {
                if g.to_bits() == f.to_bits() {
                    fused += 1;
                } else {
                    unfused += 1;
                }
            }
        }
    }
    println!("fma: {fused} lanes fused, {unfused} unfused (where the two differ; relaxed SIMD: {RELAXED})");
    assert!(
        fused + unfused > 0,
        "no inputs where fused and unfused differ"
    );
    // One host, one answer: the relaxed madd is fused on every lane or on none.
    assert!(
        fused == 0 || unfused == 0,
        "fma mixes fused ({fused}) and unfused ({unfused}) lanes"
    );
    if !RELAXED {
        assert_eq!(
            fused > 0,
            plain_fused,
            "the simd128 / baseline fma changed rounding"
        );
    }
}

#[test]
fn pow2i_is_exact_on_its_range() {
    let all: Vec<f32> = (-126..=127).map(|k| k as f32).collect();
    for n in lengths() {
        let ns: Vec<f32> = all.iter().copied().cycle().take(n).collect();
        let got = lanewise([&ns], |s, [n]| s.pow2i(n));
        for (k, g) in ns.iter().zip(&got) {
            let want = (*k as f64).exp2() as f32;
            assert_eq!(
                g.to_bits(),
                want.to_bits(),
                "pow2i({k}) n={n}: {g} vs {want}"
            );
        }
    }
}

#[test]
fn select_lt_matches_the_scalar_comparison_with_nan_zeros_and_infinities() {
    let special = [
        0.0,
        -0.0,
        1.0,
        -1.0,
        f32::NAN,
        -f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MIN_POSITIVE,
        1e-45,
        -1e-45,
        f32::MAX,
    ];
    for n in lengths() {
        // Every pair of specials, then values.
        let pairs = special.len() * special.len();
        let a: Vec<f32> = (0..n)
            .map(|i| {
                if i < pairs {
                    special[i / special.len()]
                } else {
                    values(1, i as u64)[0]
                }
            })
            .collect();
        let b: Vec<f32> = (0..n)
            .map(|i| {
                if i < pairs {
                    special[i % special.len()]
                } else {
                    values(1, 7 * i as u64)[0]
                }
            })
            .collect();
        let (x, y) = (values(n, 21), values(n, 22));
        let got = lanewise([&a, &b, &x, &y], |s, [a, b, x, y]| s.select_lt(a, b, x, y));
        for i in 0..n {
            let want = if a[i] < b[i] { x[i] } else { y[i] };
            assert_eq!(
                got[i].to_bits(),
                want.to_bits(),
                "select_lt n={n} lane {i}: {} < {}",
                a[i],
                b[i]
            );
        }
    }
}
