//! Many episodes at once, one scoped thread per chunk.
//!
//! Each episode has its own `mjData` (and, where the context changes the model, its own
//! `mjModel`), so the simulations share nothing mutable and run in parallel; the results are
//! those of a serial loop. We use scoped threads over MuJoCo's batch API (`mjb_apply`):
//! the environments' models differ per context, the closure borrows the segments directly,
//! errors come back as values, and no thread pool outlives the call (nothing for a forked
//! child to inherit).

use std::collections::HashSet;

use crate::episode::Episode;
use crate::error::{Result, SimError};
use crate::library::Library;

/// The inputs of one segment (one row per control step; stiffness row-major 3×3).
#[derive(Debug, Clone, Copy)]
pub struct Segment<'a> {
    pub p_d: &'a [[f64; 3]],
    pub v_d: &'a [[f64; 3]],
    pub stiffness: &'a [[f64; 9]],
}

/// Runs `segments[i]` on `episodes[i]` for every i, on up to `threads` threads; returns the
/// steps each executed. Inputs are checked before any episode runs; two episodes on the same
/// `mjData` are refused.
pub fn run_parallel(
    lib: &Library,
    episodes: &mut [Episode],
    segments: &[Segment<'_>],
    threads: usize,
) -> Result<Vec<usize>> {
    if episodes.len() != segments.len() {
        return Err(SimError::shape(
            "batch",
            format!("{} segments, one per episode", episodes.len()),
            format!("{}", segments.len()),
        ));
    }
    let mut seen = HashSet::new();
    for e in episodes.iter() {
        if !seen.insert(e.sim().data_ptr() as usize) {
            return Err(SimError::parameter(
                "episodes",
                "two episodes share one MjData; give each environment its own",
            ));
        }
    }
    for s in segments {
        Episode::check_segment(s.p_d, s.v_d, s.stiffness)?;
    }
    let n = episodes.len();
    let mut steps = vec![0usize; n];
    if n == 0 {
        return Ok(steps);
    }
    let threads = threads.clamp(1, n);
    let chunk = n.div_ceil(threads);
    let run_chunk = |eps: &mut [Episode], segs: &[Segment<'_>], out: &mut [usize]| -> Result<()> {
        for ((e, s), o) in eps.iter_mut().zip(segs).zip(out.iter_mut()) {
            *o = e.run(lib, s.p_d, s.v_d, s.stiffness)?;
        }
        Ok(())
    };
    if threads == 1 {
        run_chunk(episodes, segments, &mut steps)?;
        return Ok(steps);
    }
    std::thread::scope(|scope| {
        let handles: Vec<_> = episodes
            .chunks_mut(chunk)
            .zip(segments.chunks(chunk))
            .zip(steps.chunks_mut(chunk))
            .map(|((eps, segs), out)| scope.spawn(move || run_chunk(eps, segs, out)))
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(SimError::parameter("episodes", "a worker thread panicked"))
                })
            })
            .collect::<Result<Vec<()>>>()
    })?;
    Ok(steps)
}
