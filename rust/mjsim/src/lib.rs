//! Native execution of push-button episodes on the MuJoCo library of the installed `mujoco`
//! Python wheel.
//!
//! The per-step work of an episode — the Cartesian impedance law, the
//! `mj_step1 → control → mj_step2` loop, the contact force on the cap, the press bookkeeping
//! and the instability checks — runs here, with no Python per step. The model and data are the
//! ones the Python package holds (`MjModel._address`, `MjData._address`); the library is the
//! wheel's own `libmujoco.so.<version>`, opened at run time (the same soname resolves to the
//! instance already loaded by Python) and refused unless `mj_version()` equals the version
//! whose headers produced [`bindings`].
//!
//! The `unsafe` of kmpgym lives in this crate — [`library`] (symbols) and [`sim`] (reads and
//! writes through the raw `mjModel*`/`mjData*`, bounds-checked against the model's sizes) —
//! plus the bindings' calls of the one unsafe constructor, [`SimHandle::from_raw`], where the
//! Python objects that own the pointers are held. `spdkmp` has none.

pub mod batch;
#[allow(
    non_camel_case_types,
    non_snake_case,
    non_upper_case_globals,
    dead_code,
    clippy::all
)]
pub mod bindings;
pub mod controller;
pub mod episode;
pub mod error;
pub mod ik;
pub mod library;
pub mod sensing;
pub mod sim;

pub use batch::run_parallel;
pub use controller::{ControllerParams, ImpedanceController};
pub use episode::{Episode, Outcome, PressRule, Traces};
pub use error::{Result, SimError};
pub use library::Library;
pub use sensing::{read_contact, ContactReading, SideLoadRule};
pub use sim::{PandaLayout, SimHandle};
