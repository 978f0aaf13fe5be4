//! Packed operands read in place from borrowed bytes (a mapped prepacked
//! file) against the same operands packed on the heap: equal values, equal
//! products bit for bit (exact and on every bf16 unit), and lengths or
//! alignments that do not fit refused. Shapes from the tile constants:
//! 0, 1, X-1, X, X+1, 2X+1 for the f32 panel width and the bf16 panel width
//! and depth.

mod common;

use std::sync::Arc;

use common::values;
use mvtap_kernels::activation::Activation;
use mvtap_kernels::conv::{Conv2d, PackedConv};
use mvtap_kernels::gemm::bf16::{PackedBf16, BF16_DEPTH, BF16_PANEL};
use mvtap_kernels::gemm::{
    gemm, gemm_on, ByteOwner, Epilogue, FastUnit, PackedB, Precision, RowMajor, SharedBytes, PANEL,
};
use mvtap_kernels::winograd::Winograd3x3;

fn around(x: usize) -> [usize; 6] {
    [0, 1, x - 1, x, x + 1, 2 * x + 1]
}

/// 8-byte aligned bytes (what a mapping's page-aligned start gives).
struct Words(Vec<u64>, usize);

impl AsRef<[u8]> for Words {
    fn as_ref(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.0)[..self.1]
    }
}

/// `parts` laid end to end in one owner (each from an 8-byte boundary),
/// and their byte ranges.
fn owner_of(parts: &[&[u8]]) -> (ByteOwner, Vec<(usize, usize)>) {
    let mut bytes = Vec::new();
    let mut ranges = Vec::new();
    for p in parts {
        while bytes.len() % 8 != 0 {
            bytes.push(0);
        }
        ranges.push((bytes.len(), p.len()));
        bytes.extend_from_slice(p);
    }
    let mut words = vec![0u64; bytes.len().div_ceil(8)];
    bytemuck::cast_slice_mut::<u64, u8>(&mut words)[..bytes.len()].copy_from_slice(&bytes);
    (Arc::new(Words(words, bytes.len())), ranges)
}

/// `b` rebuilt from its values' bytes in a borrowed buffer.
fn shared_copy(b: &PackedB) -> PackedB {
    let panels: &[u8] = bytemuck::cast_slice(b.panel_values());
    let tiles: &[u8] = bytemuck::cast_slice(b.bf16_packing().values());
    let (owner, r) = owner_of(&[panels, tiles]);
    let p = SharedBytes::new(owner.clone(), r[0].0, r[0].1).unwrap();
    let t = SharedBytes::new(owner, r[1].0, r[1].1).unwrap();
    PackedB::from_shared(b.k(), b.n(), p, Some(t)).unwrap()
}

fn units() -> Vec<FastUnit> {
    [FastUnit::Amx, FastUnit::Avx512Bf16]
        .into_iter()
        .filter(|u| {
            let have = u.available();
            if !have {
                eprintln!("no {} on this CPU: its kernel was not run", u.name());
            }
            have
        })
        .collect()
}

#[test]
fn borrowed_panels_multiply_as_the_heap_ones() {
    let m = 37;
    let mut shapes = Vec::new();
    for n in around(PANEL).into_iter().chain(around(BF16_PANEL)) {
        for k in around(BF16_DEPTH) {
            shapes.push((k, n));
        }
    }
    for (k, n) in shapes {
        let w = values(n * k, (k * 131 + n) as u64);
        let heap = PackedB::from_weight(&w, n, k);
        let borrowed = shared_copy(&heap);
        assert_eq!(borrowed, heap, "{k}x{n}: values");
        assert_eq!(
            borrowed.bf16_packing(),
            heap.bf16_packing(),
            "{k}x{n}: tiles"
        );
        // Borrowed operands hold nothing on the heap, and the fast mode
        // makes no bf16 copy of them.
        assert_eq!(borrowed.bytes(), 0, "{k}x{n}: heap bytes");
        let x = values(m * k, 7);
        let bias = values(n, 8);
        let epi = Epilogue {
            bias: Some(&bias),
            act: Activation::GeluTanh,
            accumulate: false,
        };
        let a = RowMajor::new(&x, m, k, k);
        for precision in [Precision::Exact, Precision::Fast] {
            let (mut want, mut got) = (vec![0f32; m * n], vec![0f32; m * n]);
            gemm(&a, &heap, &mut want, n, epi, precision);
            gemm(&a, &borrowed, &mut got, n, epi, precision);
            assert!(
                want.iter()
                    .map(|v| v.to_bits())
                    .eq(got.iter().map(|v| v.to_bits())),
                "{k}x{n} {}: products differ",
                precision.name()
            );
        }
        for unit in units() {
            let (mut want, mut got) = (vec![0f32; m * n], vec![0f32; m * n]);
            gemm_on(unit, &a, &heap, &mut want, n, epi);
            gemm_on(unit, &a, &borrowed, &mut got, n, epi);
            assert!(
                want.iter()
                    .map(|v| v.to_bits())
                    .eq(got.iter().map(|v| v.to_bits())),
                "{k}x{n} {}: products differ",
                unit.name()
            );
        }
        assert_eq!(borrowed.bytes(), 0, "{k}x{n}: a bf16 copy was made");
    }
}

#[test]
fn borrowed_bytes_that_do_not_fit_are_refused() {
    let (k, n) = (BF16_DEPTH + 1, PANEL + 1);
    let heap = PackedB::from_weight(&values(n * k, 3), n, k);
    let panels: &[u8] = bytemuck::cast_slice(heap.panel_values());
    let tiles: &[u8] = bytemuck::cast_slice(heap.bf16_packing().values());
    // One byte in: not f32- or bf16-aligned.
    let mut shifted = vec![0u8];
    shifted.extend_from_slice(panels);
    let (owner, r) = owner_of(&[&shifted, tiles]);
    let misaligned = SharedBytes::new(owner.clone(), r[0].0 + 1, r[0].1 - 1).unwrap();
    let e = PackedB::from_shared(k, n, misaligned, None).unwrap_err();
    assert!(e.to_string().contains("aligned"), "{e}");
    // The right bytes for another shape.
    let (owner2, r2) = owner_of(&[panels, tiles]);
    let p = SharedBytes::new(owner2.clone(), r2[0].0, r2[0].1).unwrap();
    let e = PackedB::from_shared(k + 1, n, p.clone(), None).unwrap_err();
    assert!(e.to_string().contains("values"), "{e}");
    let t = SharedBytes::new(owner2.clone(), r2[1].0, r2[1].1 - 2).unwrap();
    let e = PackedB::from_shared(k, n, p, Some(t)).unwrap_err();
    assert!(e.to_string().contains("bf16 tiles"), "{e}");
    let t = SharedBytes::new(owner2.clone(), r2[1].0 + 1, 64).unwrap();
    assert!(PackedBf16::from_shared(1, 1, t).is_err());
    // A range outside the buffer.
    assert!(SharedBytes::new(owner2, r2[1].0, r2[1].1 + 1_000_000).is_err());
}

#[test]
fn a_convolution_from_borrowed_packings_convolves_as_the_packed_one() {
    for (ci, co) in [(1, 1), (3, PANEL + 1), (BF16_DEPTH + 1, 5)] {
        for (kernel, stride, padding) in [(3, 1, 1), (3, 2, 1), (1, 1, 0), (7, 2, 3)] {
            let shape = Conv2d {
                in_channels: ci,
                out_channels: co,
                kernel,
                stride,
                padding,
            };
            let w = values(co * ci * kernel * kernel, (ci * 7 + co) as u64);
            let all = PackedConv::new(shape, &w);
            let direct = all.direct().map(shared_copy);
            let winograd = all.winograd().map(|wg| {
                let u = wg.transformed().iter().map(shared_copy).collect();
                Winograd3x3::from_transformed(ci, co, u).unwrap()
            });
            let borrowed = PackedConv::from_packings(shape, direct, winograd).unwrap();
            assert_eq!(borrowed.packed_bytes(), 0);
            let (h, w_) = (9, 11);
            let x = values(h * w_ * ci, 5);
            let bias = values(co, 6);
            let (ho, wo) = shape.output_size(h, w_);
            for precision in [Precision::Exact, Precision::Fast] {
                let mut want = vec![0f32; ho * wo * co];
                let mut got = vec![0f32; ho * wo * co];
                all.forward(&x, h, w_, Some(&bias), &mut want, precision);
                borrowed.forward(&x, h, w_, Some(&bias), &mut got, precision);
                assert!(
                    want.iter()
                        .map(|v| v.to_bits())
                        .eq(got.iter().map(|v| v.to_bits())),
                    "{shape:?} {}: outputs differ",
                    precision.name()
                );
            }
            // A 3x3 stride-1 shape without its Winograd filters is refused.
            if PackedConv::has_winograd(&shape) {
                let direct = all.direct().map(shared_copy);
                assert!(PackedConv::from_packings(shape, direct, None).is_err());
            }
        }
    }
}
