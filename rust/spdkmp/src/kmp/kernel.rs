//! The squared-exponential kernel: a branch-free $e^x$, kernel matrices, and the blocked,
//! vectorised product $k(Q, X)\,\alpha$ of the predictions.

use super::factor::column_mut;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use nalgebra::DMatrix;

/// Kernel exponents below this give exactly 0: $e^{-300} \approx 2\cdot10^{-131}$ cannot
/// change a prediction at double precision, while its products with small weights are
/// subnormal numbers, which made the kernel product 3× slower.
pub(super) const KERNEL_EXPONENT_FLOOR: f64 = -300.0;

/// Kernel exponents below this put a point out of reach: its entry is left out of the cross
/// block $B$ when it is multiplied by $L^{-1}$, and out of a block of predictions whose
/// queries are all that far ($e^{-46} \approx 10^{-20}$ of $\sigma_f^2$: far below the
/// rounding of the solves, tested against the dense products at $10^{-12}$ relative). With
/// the kernel's short reach most prior points then drop out of a via-point's column and of a
/// segment's predictions.
pub(super) const OUT_OF_REACH_EXPONENT: f64 = -46.0;

/// $e^x$ for $x \le 0$ to about 1 ulp, without branches, so that loops over it vectorise
/// (the scalar libm call dominated KMP predictions). Cody–Waite reduction
/// $x = k\ln 2 + t$, $|t| \le \ln 2/2$, a degree-13 Taylor polynomial (truncation error
/// below $10^{-17}$), and $2^k$ from its bits; 0 below [`KERNEL_EXPONENT_FLOOR`].
#[inline(always)]
pub(crate) fn exp_nonpositive(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    // fdlibm's split of ln 2: LN2_HI has trailing zero bits, so k·LN2_HI is exact.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // 1.5 · 2^52: adding it rounds to an integer k, which then sits in the low mantissa bits.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    let xc = x.max(KERNEL_EXPONENT_FLOOR);
    let shifted = xc * LOG2E + ROUND;
    let kf = shifted - ROUND;
    let t = (xc - kf * LN2_HI) - kf * LN2_LO;
    // Estrin's scheme: a short dependency chain for the 14 Taylor coefficients 1/i!.
    let t2 = t * t;
    let t4 = t2 * t2;
    let t8 = t4 * t4;
    let c = |i: u32| 1.0 / (1..=i).map(f64::from).product::<f64>();
    let p01 = 1.0 + t;
    let p23 = c(2) + c(3) * t;
    let p45 = c(4) + c(5) * t;
    let p67 = c(6) + c(7) * t;
    let p89 = c(8) + c(9) * t;
    let p1011 = c(10) + c(11) * t;
    let p1213 = c(12) + c(13) * t;
    let p03 = p01 + p23 * t2;
    let p47 = p45 + p67 * t2;
    let p811 = p89 + p1011 * t2;
    let p07 = p03 + p47 * t4;
    let p813 = p811 + p1213 * t4;
    let p = p07 + p813 * t8;
    // 2^k from the bits of `shifted` (k ≥ −1022 above the floor): no float → int conversion,
    // so the loop stays vectorised.
    let scale = f64::from_bits(shifted.to_bits().wrapping_add(1023) << 52);
    if x < KERNEL_EXPONENT_FLOOR {
        0.0
    } else {
        p * scale
    }
}

/// $\sigma_f^2 e^{-r\|a-b\|^2}$ with the predictions' [`exp_nonpositive`]: one kernel for
/// the system and the queries, and no libm call, whose underflow path (exponents below
/// −708, common for short length scales) made fitting 5× slower on glibc.
pub(super) fn kernel(sigma_f2: f64, r: f64, a: &[f64], b: &[f64]) -> f64 {
    sigma_f2 * exp_nonpositive(-r * squared_distance(a, b))
}

/// $\|a - b\|^2$, summed in order (the kernel's rounding).
pub(super) fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

pub(super) fn row(m: &DMatrix<f64>, i: usize) -> Vec<f64> {
    m.row(i).iter().copied().collect()
}

/// Kernel matrix between the rows of `a` and of `b`.
pub(super) fn kernel_matrix(
    sigma_f2: f64,
    r: f64,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
) -> DMatrix<f64> {
    let ra: Vec<Vec<f64>> = (0..a.nrows()).map(|i| row(a, i)).collect();
    let rb: Vec<Vec<f64>> = (0..b.nrows()).map(|i| row(b, i)).collect();
    DMatrix::from_fn(a.nrows(), b.nrows(), |i, j| {
        kernel(sigma_f2, r, &ra[i], &rb[j])
    })
}

/// One block of kernel values $k_{ij} = e^{-r\|q_i - x_j\|^2}$ (without $\sigma_f^2$), run
/// through `pulp`'s safe dispatch so that the loops are compiled for AVX2/FMA where the CPU
/// has them (the results are the same: no operation is fused or reordered).
pub(super) struct KernelBlock<'a> {
    r: f64,
    coords: &'a [Vec<f64>],
    rows: usize,
    inputs: &'a [Vec<f64>],
    /// The inputs (indices into `inputs`) of the block's columns, in order.
    columns: &'a [usize],
    k: &'a mut Mat<f64>,
}

impl pulp::WithSimd for KernelBlock<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        for (j, &input) in self.columns.iter().enumerate() {
            let xj = &self.inputs[input];
            let col = &mut column_mut(self.k.as_mut(), j)[..self.rows];
            col.iter_mut().for_each(|v| *v = 0.0);
            for (qc, &xc) in self.coords.iter().zip(xj) {
                for (acc, &qv) in col.iter_mut().zip(&qc[..self.rows]) {
                    let d = qv - xc;
                    *acc += d * d;
                }
            }
            for v in col.iter_mut() {
                *v = exp_nonpositive(-self.r * *v);
            }
        }
    }
}

/// Queries per block of [`kernel_times`]: the block's kernel values stay in cache.
pub(super) const QUERY_BLOCK: usize = 256;

/// $k(Q, X)\,\alpha$ for queries `[Q, b]`, inputs `[N, b]`, weights `[N, n]`. Per block of
/// queries only the inputs within reach of the block's bounding box enter (an input whose
/// exponent is below [`OUT_OF_REACH_EXPONENT`] at the box's nearest point is that far from
/// every query); their kernel block is built one input (column) at a time over plain slices,
/// which vectorises, then multiplied by faer's matmul.
pub(super) fn kernel_times(
    sigma_f2: f64,
    r: f64,
    queries: &DMatrix<f64>,
    inputs: &DMatrix<f64>,
    alpha: &DMatrix<f64>,
) -> DMatrix<f64> {
    let (q, b, total, n) = (
        queries.nrows(),
        queries.ncols(),
        inputs.nrows(),
        alpha.ncols(),
    );
    let x: Vec<Vec<f64>> = (0..total).map(|j| row(inputs, j)).collect();
    let mut out = DMatrix::zeros(q, n);
    let mut k = Mat::<f64>::zeros(QUERY_BLOCK.min(q), total);
    let mut a = Mat::<f64>::zeros(total, n);
    let mut block_out = Mat::<f64>::zeros(QUERY_BLOCK.min(q), n);
    let mut coords = vec![vec![0.0; QUERY_BLOCK]; b];
    let mut reached: Vec<usize> = Vec::with_capacity(total);
    for start in (0..q).step_by(QUERY_BLOCK) {
        let rows = QUERY_BLOCK.min(q - start);
        for (c, qc) in coords.iter_mut().enumerate() {
            for (i, v) in qc[..rows].iter_mut().enumerate() {
                *v = queries[(start + i, c)];
            }
        }
        let bounds: Vec<(f64, f64)> = coords
            .iter()
            .map(|qc| {
                let qc = &qc[..rows];
                let lo = qc.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = qc.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                (lo, hi)
            })
            .collect();
        reached.clear();
        for (j, xj) in x.iter().enumerate() {
            let gap2: f64 = xj
                .iter()
                .zip(&bounds)
                .map(|(&v, &(lo, hi))| {
                    let g = (lo - v).max(v - hi).max(0.0);
                    g * g
                })
                .sum();
            if -r * gap2 >= OUT_OF_REACH_EXPONENT {
                for c in 0..n {
                    a[(reached.len(), c)] = sigma_f2 * alpha[(j, c)];
                }
                reached.push(j);
            }
        }
        let m = reached.len();
        if m == 0 {
            continue; // every input out of reach: the block's predictions are 0
        }
        pulp::Arch::new().dispatch(KernelBlock {
            r,
            coords: &coords,
            rows,
            inputs: &x,
            columns: &reached,
            k: &mut k,
        });
        matmul(
            block_out.as_mut().subrows_mut(0, rows),
            Accum::Replace,
            k.as_ref().subrows(0, rows).subcols(0, m),
            a.as_ref().subrows(0, m),
            1.0,
            Par::Seq,
        );
        for i in 0..rows {
            for c in 0..n {
                out[(start + i, c)] = block_out[(i, c)];
            }
        }
    }
    out
}
