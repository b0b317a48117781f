//! The rigid body, the unbalance and the mounts (spec §2, §5).

use super::*;
pub use crate::model::plant::ShaftAxis;

/// Rigid body, unbalance and mounts (spec §2, §5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// Engine (motor) + frame mass M_e \[kg\].
    pub engine_mass_kg: f64,
    /// Unbalance mass M_u \[kg\] (part of the moving body).
    pub unbalance_mass_kg: f64,
    /// Eccentricity e of the unbalance mass \[m\].
    pub eccentricity_m: f64,
    /// Pitch inertia I_θ about the lateral axis through the COG [kg·m²].
    pub pitch_inertia_kg_m2: f64,
    /// Roll inertia I_φ about the longitudinal axis through the COG [kg·m²].
    pub roll_inertia_kg_m2: f64,
    /// Unbalance location (a, b) from the COG \[m\].
    pub unbalance_offset_m: [f64; 2],
    /// Height of the shaft above the COG for the horizontal force component \[m\]; 0 = off.
    #[serde(default)]
    pub shaft_height_m: f64,
    /// Axis of the shaft: `x` gives a roll moment, `y` a pitch moment.
    #[serde(default)]
    pub shaft_axis: ShaftAxis,
    /// Set the rubber damping c_s to zero when MR dampers are fitted (semi-active only).
    #[serde(default)]
    pub replace_passive_damping: bool,
    /// Mounts at (x, y) with stiffness and damping each.
    pub mounts: Vec<MountConfig>,
}

impl PlantConfig {
    pub(super) fn validate(&self) -> Result<(), ConfigError> {
        positive("plant.engine_mass_kg", self.engine_mass_kg)?;
        non_negative("plant.unbalance_mass_kg", self.unbalance_mass_kg)?;
        non_negative("plant.eccentricity_m", self.eccentricity_m)?;
        positive("plant.pitch_inertia_kg_m2", self.pitch_inertia_kg_m2)?;
        positive("plant.roll_inertia_kg_m2", self.roll_inertia_kg_m2)?;
        finite("plant.unbalance_offset_m[0]", self.unbalance_offset_m[0])?;
        finite("plant.unbalance_offset_m[1]", self.unbalance_offset_m[1])?;
        finite("plant.shaft_height_m", self.shaft_height_m)?;
        if self.mounts.is_empty() {
            return Err(ConfigError::range(
                "plant.mounts",
                "[]",
                "needs at least one mount",
            ));
        }
        if self.mounts.len() > MAX_MOUNTS {
            return Err(ConfigError::range(
                "plant.mounts",
                format!("{} mounts", self.mounts.len()),
                format!("at most {MAX_MOUNTS} mounts are supported"),
            ));
        }
        for (i, m) in self.mounts.iter().enumerate() {
            let k = format!("plant.mounts[{i}]");
            finite(&format!("{k}.position_m[0]"), m.position_m[0])?;
            finite(&format!("{k}.position_m[1]"), m.position_m[1])?;
            positive(&format!("{k}.stiffness_n_per_m"), m.stiffness_n_per_m)?;
            non_negative(&format!("{k}.damping_n_s_per_m"), m.damping_n_s_per_m)?;
        }
        // The three DOFs must be restrained: TᵀT must be non-singular.
        let mut t = nalgebra::Matrix3::<f64>::zeros();
        for m in &self.mounts {
            let v = nalgebra::Vector3::new(1.0, m.position_m[0], m.position_m[1]);
            t += v * v.transpose();
        }
        if t.determinant().abs() < 1e-12 {
            return Err(ConfigError::range(
                "plant.mounts",
                format!("{} mounts", self.mounts.len()),
                "mount positions must restrain bounce, pitch and roll (not all on one line)",
            ));
        }
        Ok(())
    }
}

/// One passive mount.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MountConfig {
    /// Name (`front`, `back`, `left`, `right`, ...).
    pub name: String,
    /// (x, y) from the COG \[m\]; x forward, y left.
    pub position_m: [f64; 2],
    /// Stiffness k_s [N/m].
    pub stiffness_n_per_m: f64,
    /// Damping c_s [N·s/m].
    pub damping_n_s_per_m: f64,
}
