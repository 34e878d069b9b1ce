//! Bindings of the core (`rust/spdkmp`), one file per core module.

pub mod gmm;
pub mod kmp;
pub mod skill;
pub mod spd;
