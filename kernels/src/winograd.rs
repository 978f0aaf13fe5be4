//! 3x3 convolutions with stride 1 and padding 1 by Winograd's minimal
//! filtering F(2x2, 3x3) (Lavin and Gray, "Fast Algorithms for
//! Convolutional Neural Networks", 2016), on HWC images.
//!
//! Each 2x2 block of output pixels ("tile") is computed from the 4x4 input
//! patch around it: the patch is transformed (`V = B^T d B`), multiplied
//! element-wise with the transformed filters (`U = G g G^T`, made once at
//! load) and summed over input channels, and transformed back
//! (`Y = A^T M A`). The sum over input channels of each of the 16
//! element-wise products is one GEMM (`[tiles][in] x [in][out]`), so the
//! multiply-adds per output pixel drop from `9 in out` to `4 in out`
//! (2.25x fewer); the transforms are additions.
//!
//! Numerics: the transforms' coefficients are 0, +-1 and +-1/2 (exact in
//! binary); `U` is computed in f64 and rounded once. The rounding error per
//! output is a small multiple of the direct convolution's (f32 sums either
//! way); tests compare with an f64 reference. Every tile's arithmetic is
//! fixed (the GEMM sums over input channels in one order), so results do
//! not depend on the thread count.

use crate::activation::Activation;
use crate::gemm::{fast_unit_kind, gemm_seq, Epilogue, LayoutError, PackedB, Precision, RowMajor};
use crate::simd::{dispatch, Isa, SimdOp};

/// Tiles transformed and multiplied together: a multiple of the GEMM's
/// 6-row register tile, small enough that the transformed tiles of the
/// widest layer (416 channels: 16 x 36 x 416 f32, 0.96 MB) stay near L2.
pub(crate) const TILES: usize = 36;
/// [`TILES`] of the fast mode: the bf16 GEMM's 32-row block (36 tiles
/// would run a second, nearly empty block).
pub(crate) const FAST_TILES: usize = 32;

/// `G` of F(2, 3): the filter transform (4 x 3).
const G: [[f64; 3]; 4] = [
    [1.0, 0.0, 0.0],
    [0.5, 0.5, 0.5],
    [0.5, -0.5, 0.5],
    [0.0, 0.0, 1.0],
];

/// A 3x3, stride-1, padding-1 convolution with its filters transformed and
/// packed once.
pub struct Winograd3x3 {
    in_channels: usize,
    out_channels: usize,
    /// The transformed filters, one `[in][out]` GEMM operand per element
    /// `xi = 4 i + j` of the 4x4 transform.
    u: Vec<PackedB>,
}

impl Winograd3x3 {
    /// Transforms and packs `weight` (PyTorch's `[out][in][3][3]`).
    pub fn new(in_channels: usize, out_channels: usize, weight: &[f32]) -> Self {
        let (ci, co) = (in_channels, out_channels);
        assert_eq!(weight.len(), co * ci * 9, "winograd: weight shape");
        // ut[xi][c][o]
        let mut ut = vec![0f32; 16 * ci * co];
        for o in 0..co {
            for c in 0..ci {
                let g = &weight[(o * ci + c) * 9..][..9];
                // G g: 4 x 3 (rows i, columns kx).
                let mut gg = [[0f64; 3]; 4];
                for (i, row) in gg.iter_mut().enumerate() {
                    for (kx, v) in row.iter_mut().enumerate() {
                        *v = (0..3).map(|ky| G[i][ky] * g[ky * 3 + kx] as f64).sum();
                    }
                }
                for (i, row) in gg.iter().enumerate() {
                    for j in 0..4 {
                        let u: f64 = (0..3).map(|kx| row[kx] * G[j][kx]).sum();
                        ut[((4 * i + j) * ci + c) * co + o] = u as f32;
                    }
                }
            }
        }
        let u = ut
            .chunks_exact(ci * co)
            .map(|m| PackedB::from_rows(m, ci, co))
            .collect();
        Self {
            in_channels,
            out_channels,
            u,
        }
    }

    /// From transformed filters packed earlier (a prepacked weight file):
    /// the 16 operands of [`Self::transformed`], each `in` x `out`.
    pub fn from_transformed(
        in_channels: usize,
        out_channels: usize,
        u: Vec<PackedB>,
    ) -> Result<Self, LayoutError> {
        if u.len() != 16 {
            return Err(LayoutError(format!(
                "winograd: {} transformed filters, expected 16",
                u.len()
            )));
        }
        if let Some(b) = u
            .iter()
            .find(|b| b.k() != in_channels || b.n() != out_channels)
        {
            return Err(LayoutError(format!(
                "winograd: a transformed filter is {}x{}, expected {in_channels}x{out_channels}",
                b.k(),
                b.n()
            )));
        }
        Ok(Self {
            in_channels,
            out_channels,
            u,
        })
    }

    /// (input, output) channels.
    pub fn channels(&self) -> (usize, usize) {
        (self.in_channels, self.out_channels)
    }

    /// The transformed filters: operand `xi = 4 i + j` of the 4x4 transform
    /// is `U[i][j]` as an `[in][out]` GEMM operand.
    pub fn transformed(&self) -> &[PackedB] {
        &self.u
    }

    /// Bytes of the packed transformed filters.
    pub fn packed_bytes(&self) -> usize {
        self.u.iter().map(PackedB::bytes).sum()
    }

    /// Convolves `input` (`[h][w][in]`) into `out` (`[h][w][out]`, bias
    /// added when given). At [`Precision::Fast`], where the CPU has a bf16
    /// unit, the 16 products over input channels take bf16 operands (the
    /// transformed tiles and filters rounded once) with f32 accumulation;
    /// the transforms stay f32.
    pub fn forward(
        &self,
        input: &[f32],
        h: usize,
        w: usize,
        bias: Option<&[f32]>,
        out: &mut [f32],
        precision: Precision,
    ) {
        let (ci, co) = (self.in_channels, self.out_channels);
        assert_eq!(
            input.len(),
            h * w * ci,
            "winograd: input is not {h}x{w}x{ci}"
        );
        assert_eq!(
            out.len(),
            h * w * co,
            "winograd: output is not {h}x{w}x{co}"
        );
        if let Some(b) = bias {
            assert_eq!(b.len(), co, "winograd: bias is not {co}");
        }
        if h == 0 || w == 0 {
            return;
        }
        let fast = precision == Precision::Fast && fast_unit_kind().is_some();
        let group_tiles = if fast { FAST_TILES } else { TILES };
        let tiles_x = w.div_ceil(2);
        // Bands of tile rows, the unit of threading (each writes its own
        // output rows); about two tile groups each.
        let band_rows = (2 * group_tiles).div_ceil(tiles_x);
        let band_len = 2 * band_rows * w * co;
        crate::par::for_each_chunk(out, band_len, |band, rows| {
            // The transformed tiles live in buffers kept from band to band
            // (and convolution to convolution) on each thread, not zeroed
            // per call: the products read only the rows of the group's
            // tiles, which the input transform writes first, and the
            // output transform only the rows the products write.
            let (mut v, mut m) = TRANSFORMED.take();
            for (buf, len) in [
                (&mut v, 16 * group_tiles * ci),
                (&mut m, 16 * group_tiles * co),
            ] {
                if buf.len() < len {
                    buf.resize(len, 0.0);
                }
            }
            let ty0 = band * band_rows;
            let band_tiles = rows.len().div_ceil(2 * w * co) * tiles_x;
            let mut t0 = 0;
            while t0 < band_tiles {
                let n = group_tiles.min(band_tiles - t0);
                let group = Group {
                    x: input,
                    h,
                    w,
                    tiles_x,
                    ty0,
                    first: t0,
                    count: n,
                    stride: group_tiles,
                };
                dispatch(InputTransform {
                    group,
                    channels: ci,
                    v: &mut v,
                });
                let epi = Epilogue {
                    bias: None,
                    act: Activation::None,
                    accumulate: false,
                };
                for (xi, u) in self.u.iter().enumerate() {
                    let a = RowMajor::new(&v[xi * group_tiles * ci..], n, ci, ci);
                    let m = &mut m[xi * group_tiles * co..];
                    gemm_seq(&a, u, m, co, epi, precision);
                }
                dispatch(OutputTransform {
                    group,
                    channels: co,
                    m: &m,
                    bias,
                    out: rows,
                });
                t0 += n;
            }
            TRANSFORMED.set((v, m));
        });
    }
}

thread_local! {
    /// [`Winograd3x3::forward`]'s transformed input and product tiles.
    static TRANSFORMED: std::cell::Cell<(Vec<f32>, Vec<f32>)> =
        const { std::cell::Cell::new((Vec::new(), Vec::new())) };
}

/// A run of tiles of one band: tile `first + t` of the band is at tile row
/// `ty0 + (first + t) / tiles_x`, column `(first + t) % tiles_x`.
#[derive(Clone, Copy)]
struct Group<'a> {
    x: &'a [f32],
    h: usize,
    w: usize,
    tiles_x: usize,
    ty0: usize,
    first: usize,
    count: usize,
    /// Tiles per group in the transformed buffers' layout.
    stride: usize,
}

impl Group<'_> {
    /// (tile row relative to the band, tile column) of tile `t`.
    fn tile(&self, t: usize) -> (usize, usize) {
        let i = self.first + t;
        (i / self.tiles_x, i % self.tiles_x)
    }
}

/// `V = B^T d B` of every tile of a group, written to
/// `v[(xi * stride + t) * channels + c]`.
struct InputTransform<'a, 'b> {
    group: Group<'a>,
    channels: usize,
    v: &'b mut [f32],
}

impl SimdOp for InputTransform<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Isa>(self, s: S) {
        let Self {
            group,
            channels: ci,
            v,
        } = self;
        let g = group;
        let zero = [0f32; 16];
        for t in 0..g.count {
            let (ry, tx) = g.tile(t);
            let (y0, x0) = (2 * (g.ty0 + ry) as isize - 1, 2 * tx as isize - 1);
            // Start of each patch pixel's channels, None outside the image.
            let mut at = [[None; 4]; 4];
            for (r, row) in at.iter_mut().enumerate() {
                for (q, p) in row.iter_mut().enumerate() {
                    let (y, x) = (y0 + r as isize, x0 + q as isize);
                    if y >= 0 && x >= 0 && (y as usize) < g.h && (x as usize) < g.w {
                        *p = Some((y as usize * g.w + x as usize) * ci);
                    }
                }
            }
            let mut c = 0;
            while c < ci {
                let lanes = S::LANES.min(ci - c);
                let load = |p: Option<usize>| match p {
                    Some(i) => s.load_n(&g.x[i + c..], lanes),
                    None => s.load(&zero),
                };
                // Rows: t[i][q] = (B^T d)[i][q].
                let mut tr = [[s.zero(); 4]; 4];
                for q in 0..4 {
                    let d = [
                        load(at[0][q]),
                        load(at[1][q]),
                        load(at[2][q]),
                        load(at[3][q]),
                    ];
                    tr[0][q] = s.sub(d[0], d[2]);
                    tr[1][q] = s.add(d[1], d[2]);
                    tr[2][q] = s.sub(d[2], d[1]);
                    tr[3][q] = s.sub(d[1], d[3]);
                }
                // Columns: V[i][j] = (t B)[i][j].
                for (i, r) in tr.iter().enumerate() {
                    let vals = [
                        s.sub(r[0], r[2]),
                        s.add(r[1], r[2]),
                        s.sub(r[2], r[1]),
                        s.sub(r[1], r[3]),
                    ];
                    for (j, &x) in vals.iter().enumerate() {
                        let o = ((4 * i + j) * g.stride + t) * ci + c;
                        s.store_n(&mut v[o..], lanes, x);
                    }
                }
                c += lanes;
            }
        }
    }
}

/// `Y = A^T M A` (+ bias) of every tile of a group into its band's output
/// rows.
struct OutputTransform<'a, 'b> {
    group: Group<'a>,
    channels: usize,
    m: &'b [f32],
    bias: Option<&'a [f32]>,
    out: &'b mut [f32],
}

impl SimdOp for OutputTransform<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Isa>(self, s: S) {
        let Self {
            group: g,
            channels: co,
            m,
            bias,
            out,
        } = self;
        let band_rows = out.len() / (g.w * co);
        for t in 0..g.count {
            let (ry, tx) = g.tile(t);
            let mut c = 0;
            while c < co {
                let lanes = S::LANES.min(co - c);
                let load = |o: usize| s.load_n(&m[o..], lanes);
                let b = match bias {
                    Some(b) => s.load_n(&b[c..], lanes),
                    None => s.zero(),
                };
                // Rows: r[a][j] = (A^T M)[a][j].
                let mut r = [[s.zero(); 4]; 2];
                for j in 0..4 {
                    let mm: [S::F; 4] =
                        std::array::from_fn(|i| load(((4 * i + j) * g.stride + t) * co + c));
                    r[0][j] = s.add(s.add(mm[0], mm[1]), mm[2]);
                    r[1][j] = s.sub(s.sub(mm[1], mm[2]), mm[3]);
                }
                for (a, ra) in r.iter().enumerate() {
                    let y = [
                        s.add(s.add(s.add(ra[0], ra[1]), ra[2]), b),
                        s.add(s.sub(s.sub(ra[1], ra[2]), ra[3]), b),
                    ];
                    let oy = 2 * ry + a;
                    if oy >= band_rows {
                        continue;
                    }
                    for (q, &yv) in y.iter().enumerate() {
                        let ox = 2 * tx + q;
                        if ox >= g.w {
                            continue;
                        }
                        let o = (oy * g.w + ox) * co + c;
                        s.store_n(&mut out[o..], lanes, yv);
                    }
                }
                c += lanes;
            }
        }
    }
}
