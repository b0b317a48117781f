//! Controllers only: the force-tracking PI, the outer PID / fuzzy PID / skyhook laws and the
//! constant-current baselines.
//!
//! Each law is a small `Copy` state machine advanced once per control period; none allocates.
//! Must not import `sim`, `ga`, the CLI, rand or rayon.

pub mod force_pi;
pub mod fuzzy;
pub mod outer;

pub use force_pi::ForcePi;
pub use fuzzy::FuzzyScheduler;
pub use outer::{Command, Outer, OuterState};
