//! Physics only: the 3-DOF plant, the unbalance excitation and the MR damper models.
//!
//! Must not import `control`, `sim`, `ga`, the CLI, rand or rayon.

pub mod damper;
pub(crate) mod indices;
pub mod plant;
pub mod tanh;

pub use damper::{BranchMode, DamperModel, Held};
pub use plant::{Excitation, Mount, Plant, ShaftAxis, Unbalance};
