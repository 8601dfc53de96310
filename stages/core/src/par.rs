//! Data parallelism without a thread pool crate, and the dot products the hot loops share.
//! [`par_map`] maps a function over a slice on a few scoped threads, results in item order.
//! Callers split their work into fixed-size chunks, so the order of every floating-point
//! reduction, and hence every artefact byte, is the same on one core or eight. [`dot`] sums in
//! four lanes; [`dot2`] and [`dot_tile`] form two or four such dots in one pass, each summed
//! exactly as [`dot`] sums it.

/// Threads to use: the machine's parallelism, at most 8 (asked once: the answer reads cgroup
/// files, a syscall storm per call otherwise).
pub fn threads() -> usize {
    static THREADS: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *THREADS.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()).min(8))
}

/// Map `f` over `items` on up to [`threads`] scoped threads, results in item order (so
/// reductions over them are deterministic).
pub fn par_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    // (One item never asks for the thread count, which costs a cgroup read the first time.)
    if items.len() < 2 || threads() < 2 {
        return items.iter().map(&f).collect();
    }
    let threads = threads();
    let per = items.len().div_ceil(threads);
    std::thread::scope(|s| {
        let handles: Vec<_> = items
            .chunks(per)
            .map(|part| {
                let f = &f;
                s.spawn(move || part.iter().map(f).collect::<Vec<R>>())
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("worker panicked"))
            .collect()
    })
}

/// Split `0..n` into chunks of `size` (the last one shorter).
pub fn chunk_ranges(n: usize, size: usize) -> Vec<(usize, usize)> {
    (0..n.div_ceil(size))
        .map(|c| (c * size, ((c + 1) * size).min(n)))
        .collect()
}

/// Dot product in four independent lanes (the compiler vectorises it), summed in a fixed order.
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// `(dot(v, a), dot(v, b))`, each summed exactly as [`dot`] sums it, in one pass over `v`.
#[inline]
pub fn dot2(v: &[f64], a: &[f64], b: &[f64]) -> (f64, f64) {
    let mut acc_a = [0.0f64; 4];
    let mut acc_b = [0.0f64; 4];
    let (cv, ca, cb) = (v.chunks_exact(4), a.chunks_exact(4), b.chunks_exact(4));
    let (rv, ra, rb) = (cv.remainder(), ca.remainder(), cb.remainder());
    for ((x, y), z) in cv.zip(ca).zip(cb) {
        for l in 0..4 {
            acc_a[l] += x[l] * y[l];
            acc_b[l] += x[l] * z[l];
        }
    }
    let mut sa = (acc_a[0] + acc_a[1]) + (acc_a[2] + acc_a[3]);
    let mut sb = (acc_b[0] + acc_b[1]) + (acc_b[2] + acc_b[3]);
    for ((x, y), z) in rv.iter().zip(ra).zip(rb) {
        sa += x * y;
        sb += x * z;
    }
    (sa, sb)
}

/// The 2 x 2 tile `[[dot(a0, b0), dot(a0, b1)], [dot(a1, b0), dot(a1, b1)]]`, each summed
/// exactly as [`dot`] sums it, loading every slice once (all four of the same length).
#[inline]
pub fn dot_tile(a0: &[f64], a1: &[f64], b0: &[f64], b1: &[f64]) -> [[f64; 2]; 2] {
    let n = a0.len();
    assert!(a1.len() == n && b0.len() == n && b1.len() == n, "equal lengths");
    let mut acc = [[[0.0f64; 4]; 2]; 2];
    let full = n - n % 4;
    for i in (0..full).step_by(4) {
        for l in 0..4 {
            let (x0, x1, y0, y1) = (a0[i + l], a1[i + l], b0[i + l], b1[i + l]);
            acc[0][0][l] += x0 * y0;
            acc[0][1][l] += x0 * y1;
            acc[1][0][l] += x1 * y0;
            acc[1][1][l] += x1 * y1;
        }
    }
    let mut out = [[0.0; 2]; 2];
    for (r, (x, row)) in [a0, a1].iter().zip(&acc).enumerate() {
        for (c, (y, a)) in [b0, b1].iter().zip(row).enumerate() {
            let mut s = (a[0] + a[1]) + (a[2] + a[3]);
            for i in full..n {
                s += x[i] * y[i];
            }
            out[r][c] = s;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_back_in_item_order() {
        let items: Vec<usize> = (0..1000).collect();
        let out = par_map(&items, |&i| i * 3);
        assert_eq!(out, items.iter().map(|i| i * 3).collect::<Vec<_>>());
        assert_eq!(chunk_ranges(5, 2), vec![(0, 2), (2, 4), (4, 5)]);
        assert!(chunk_ranges(0, 2).is_empty());
    }

    #[test]
    fn dot2_and_dot_tile_are_plain_dots_bit_for_bit() {
        for n in [0, 1, 3, 4, 7, 64, 193] {
            let v: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
            let a: Vec<f64> = (0..n).map(|i| (i as f64 * 1.3).cos() * 1e3).collect();
            let b: Vec<f64> = (0..n).map(|i| 1.0 / (1.0 + i as f64)).collect();
            let (x, y) = dot2(&v, &a, &b);
            assert_eq!(
                (x.to_bits(), y.to_bits()),
                (dot(&v, &a).to_bits(), dot(&v, &b).to_bits())
            );
            let w: Vec<f64> = (0..n).map(|i| (i as f64).sqrt() - 3.0).collect();
            let tile = dot_tile(&v, &w, &a, &b);
            let want = [[dot(&v, &a), dot(&v, &b)], [dot(&w, &a), dot(&w, &b)]];
            assert_eq!(
                tile.map(|r| r.map(f64::to_bits)),
                want.map(|r| r.map(f64::to_bits))
            );
        }
    }
}
