//! Controllers only: the force-tracking PI, the outer PID / fuzzy PID / skyhook laws, balance
//! logic, the envelope-scheduled controller and the constant-current baselines.
//!
//! Each law is a small `Copy` state machine advanced once per control period; none allocates.
//! Must not import `sim`, `ga`, the CLI, rand or rayon.

pub mod balance;
pub mod force_pi;
pub mod fuzzy;
pub mod outer;
pub mod scheduled;

pub use balance::Balance;
pub use force_pi::ForcePi;
pub use fuzzy::FuzzyScheduler;
pub use outer::{Command, Outer, OuterState};
pub use scheduled::Scheduled;

/// What an outer controller sees of its mount at the start of a control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Signals {
    /// Mount acceleration z̈_i at the end of the previous step [m/s²].
    pub acc: f64,
    /// Mount velocity ż_i [m/s].
    pub vel: f64,
    /// Mount displacement z_i \[m\].
    pub disp: f64,
    /// Stiffness of the mount the damper sits at [N/m] (the sum over mounts for a single
    /// damper away from the mounts).
    pub stiffness: f64,
    /// Engine speed as the ECU reports it \[Hz\].
    pub speed_hz: f64,
}
