//! The Python bindings of the whole package: the private module `kmpgym._spdkmp`. Glue only:
//! argument conversion, one error mapping, GIL release. `core/` binds the core
//! (`rust/spdkmp`, one file per core module), `runner.rs` the native MuJoCo runner
//! (`rust/mjsim`). The public API lives in the `kmpgym` package.

use pyo3::prelude::*;

mod args;
mod convert;
mod core;
mod errors;
mod runner;

use crate::core::{gmm, kmp, skill, spd};

#[pymodule]
fn _spdkmp(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("SKILL_FORMAT_VERSION", spdkmp::skill::FORMAT_VERSION)?;
    spd::register(m)?;
    gmm::register(m)?;
    kmp::register(m)?;
    skill::register(m)?;
    m.add("LEARN_DEFAULTS", skill::learn_defaults(m.py())?)?;
    runner::register(m)?;
    Ok(())
}
