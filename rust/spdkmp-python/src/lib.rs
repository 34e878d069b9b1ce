//! Python bindings of `spdkmp`: the private module `kmpgym._spdkmp`. Glue only: argument
//! conversion, error mapping, GIL release. The public API lives in the `kmpgym` package.

use pyo3::prelude::*;

mod args;
mod convert;
mod errors;
mod gmm;
mod kmp;
mod sim;
mod skill;
mod spd;

#[pymodule]
fn _spdkmp(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("SKILL_FORMAT_VERSION", spdkmp::skill::FORMAT_VERSION)?;
    spd::register(m)?;
    gmm::register(m)?;
    kmp::register(m)?;
    skill::register(m)?;
    m.add("LEARN_DEFAULTS", skill::learn_defaults(m.py())?)?;
    sim::register(m)?;
    Ok(())
}
