//! # spdkmp
//!
//! Learning and adaptation of SPD-matrix robot skills (Abu-Dakka, Huang, Silvério, Kyrki,
//! *A probabilistic framework for learning geometry-based robot manipulation skills*,
//! Robotics and Autonomous Systems 2021):
//!
//! * [`spd`]: geometry of the SPD manifold (Cholesky/Mandel vectors, log/exp maps, Karcher
//!   mean, distances);
//! * [`gmm`]: Gaussian mixtures fitted by EM;
//! * [`gmr`](mod@gmr): Gaussian mixture regression;
//! * [`kmp`]: Kernelized Movement Primitives with block-extended via-points;
//! * [`skill`]: the paper's Algorithm 1 ([`skill::SpdSkill`], [`skill::TrajectorySkill`]).
//!
//! Every fallible function returns [`Result`] with a typed [`Error`]; nothing panics on bad
//! input.

// Index loops mirror the matrix formulas in the docs; iterator chains would hide them.
#![allow(clippy::needless_range_loop)]

pub mod error;
pub mod gmm;
pub mod gmr;
pub mod kmp;
mod numerics;
mod rng;
pub mod skill;
pub mod spd;

pub use error::{Error, Result};
pub use gmm::{Gmm, GmmFit, GmmInit, GmmParams};
pub use gmr::{gmr, GmrPrediction};
pub use kmp::{InsertMode, KernelScale, KernelVariance, Kmp, KmpParams, RefPoints};
pub use numerics::{numerics_info, NumericsInfo};
pub use skill::{MatrixBatch, SkillParams, SpdMapping, SpdSkill, TrajectorySkill};
pub use spd::Metric;
