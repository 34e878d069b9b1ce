//! How many threads faer's dense algebra may use: none in a forked child, one for the
//! small systems of the RL hot path.

use faer::Par;
use std::sync::OnceLock;

/// The process that first asked for parallelism. faer runs on rayon's global pool, whose
/// worker threads do not survive `fork`: a forked child (Gymnasium's async vector env,
/// multiprocessing) that touched the inherited pool would wait forever on threads that do not
/// exist. So a child runs the dense algebra sequentially (no global state to re-create).
static PARALLEL_PID: OnceLock<u32> = OnceLock::new();

/// Systems smaller than this are solved on one thread: for them (e.g. extending a 1200-row
/// factor by a few via-points, the RL hot path) waking the pool costs more than it saves.
const PARALLEL_MIN_ROWS: usize = 2048;

/// The parallelism for faer calls; every faer entry point of this module asks here first
/// (faer's own defaults, e.g. inside `llt`, read the global setting this adjusts).
fn par() -> Par {
    let me = std::process::id();
    if *PARALLEL_PID.get_or_init(|| me) != me {
        faer::set_global_parallelism(Par::Seq);
    }
    faer::get_global_parallelism()
}

/// [`par`] for a system of `rows` rows.
pub(super) fn par_for(rows: usize) -> Par {
    let p = par();
    if rows < PARALLEL_MIN_ROWS {
        Par::Seq
    } else {
        p
    }
}

/// Threads of faer's dense algebra for systems of ≥ [`PARALLEL_MIN_ROWS`] rows (1 in a forked
/// child).
pub(crate) fn parallel_threads() -> usize {
    match par() {
        Par::Seq => 1,
        Par::Rayon(n) => n.get(),
    }
}
