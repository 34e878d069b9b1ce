//! Initial responsibilities: equal bins along the first coordinate, or k-means++.

use nalgebra::DMatrix;

use crate::rng::SplitMix64;

pub(super) fn equal_bins_responsibilities(data: &DMatrix<f64>, g: usize) -> DMatrix<f64> {
    let n = data.nrows();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| data[(a, 0)].total_cmp(&data[(b, 0)]).then(a.cmp(&b)));
    let mut resp = DMatrix::zeros(g, n);
    for (rank, &i) in order.iter().enumerate() {
        resp[((rank * g) / n, i)] = 1.0;
    }
    resp
}

fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

pub(super) fn kmeans_responsibilities(xt: &DMatrix<f64>, g: usize, seed: u64) -> DMatrix<f64> {
    let (d, n) = xt.shape();
    let mut rng = SplitMix64::new(seed);
    let col = |i: usize| xt.column(i).iter().copied().collect::<Vec<f64>>();
    let mut centers: Vec<Vec<f64>> = vec![col(rng.below(n))];
    let mut best: Vec<f64> = (0..n)
        .map(|i| sq_dist(xt.column(i).as_slice(), &centers[0]))
        .collect();
    while centers.len() < g {
        let total: f64 = best.iter().sum();
        let pick = if total > 0.0 {
            let target = rng.next_f64() * total;
            let mut acc = 0.0;
            let mut chosen = n - 1;
            for (i, b) in best.iter().enumerate() {
                acc += b;
                if acc > target {
                    chosen = i;
                    break;
                }
            }
            chosen
        } else {
            rng.below(n)
        };
        centers.push(col(pick));
        let c = centers.last().expect("just pushed");
        for (i, b) in best.iter_mut().enumerate() {
            *b = b.min(sq_dist(xt.column(i).as_slice(), c));
        }
    }
    let mut labels = vec![0usize; n];
    for _ in 0..50 {
        let mut changed = false;
        for (i, label) in labels.iter_mut().enumerate() {
            let x = xt.column(i);
            let (k, _) = centers
                .iter()
                .enumerate()
                .map(|(k, c)| (k, sq_dist(x.as_slice(), c)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("at least one center");
            if *label != k {
                *label = k;
                changed = true;
            }
        }
        let mut sums = vec![vec![0.0; d]; g];
        let mut counts = vec![0usize; g];
        for (i, &k) in labels.iter().enumerate() {
            counts[k] += 1;
            for (s, x) in sums[k].iter_mut().zip(xt.column(i).iter()) {
                *s += x;
            }
        }
        for k in 0..g {
            if counts[k] > 0 {
                centers[k] = sums[k].iter().map(|s| s / counts[k] as f64).collect();
            }
        }
        if !changed {
            break;
        }
    }
    let mut resp = DMatrix::zeros(g, n);
    for (i, &k) in labels.iter().enumerate() {
        resp[(k, i)] = 1.0;
    }
    resp
}
