use nalgebra::DMatrix;
use spdkmp::GmmParams;
fn main() {
    let mut s = 1u64;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64) / ((1u64 << 53) as f64)
    };
    let data = DMatrix::from_fn(1000, 4, |i, j| ((i % 4) as f64) * 3.0 + next() + j as f64);
    let t = std::time::Instant::now();
    for _ in 0..10 {
        let _ = GmmParams::new(4).tol(0.0).max_iter(100).fit(&data).unwrap();
    }
    println!("{:?} per fit", t.elapsed() / 10);
}
