//! `simulate --mat FILE.mat`: the time series and metrics of every scenario as a MATLAB v7
//! MAT-file, through matrw (pure Rust). One struct variable per scenario (`scenario_1`, …),
//! plus `controller`, `frequencies_hz`, `mrtune_version` and `meta` (the dampers' and mounts'
//! names and geometry, the integration step and the control period).

use std::path::Path;

use anyhow::{anyhow, Result};
use indexmap::IndexMap;
use matrw::{MatFile, MatVariable, MatlabType, NumericArray, Structure};

use mrtune::sim::report::ScenarioReport;
use mrtune::sim::MemoryTrace;

/// A column vector.
fn column(v: Vec<f64>) -> Result<MatVariable> {
    let n = v.len();
    Ok(MatVariable::NumericArray(
        NumericArray::new(vec![n, 1], MatlabType::from(v), None).map_err(|e| anyhow!("{e:?}"))?,
    ))
}

fn scalar(x: f64) -> Result<MatVariable> {
    Ok(MatVariable::NumericArray(
        NumericArray::new(vec![1, 1], MatlabType::from(vec![x]), None)
            .map_err(|e| anyhow!("{e:?}"))?,
    ))
}

/// A samples × columns matrix (MATLAB stores it column-major).
fn matrix(rows: &[Vec<f64>]) -> Result<MatVariable> {
    let n = rows.len();
    let m = rows.first().map_or(0, |r| r.len());
    let mut data = Vec::with_capacity(n * m);
    for j in 0..m {
        for r in rows {
            data.push(r.get(j).copied().unwrap_or(f64::NAN));
        }
    }
    Ok(MatVariable::NumericArray(
        NumericArray::new(vec![n, m], MatlabType::from(data), None)
            .map_err(|e| anyhow!("{e:?}"))?,
    ))
}

/// A 1×n cell array of strings (None for no strings: matrw has no empty cell).
fn names(v: &[String]) -> Option<MatVariable> {
    (!v.is_empty()).then(|| {
        MatVariable::from(
            v.iter()
                .map(|s| MatVariable::from(s.as_str()))
                .collect::<Vec<_>>(),
        )
    })
}

/// The geometry and timing a reader needs beside the time series (the file's `meta`).
pub struct Meta {
    /// The dampers, in the columns' order: name, position (x, y) on the body \[m\] and the
    /// stiffness each works against \[N/m\].
    pub dampers: Vec<(String, f64, f64, f64)>,
    /// The mounts: name, position (x, y) \[m\], stiffness \[N/m\] and damping [N·s/m].
    pub mounts: Vec<(String, f64, f64, f64, f64)>,
    pub integration_step_s: f64,
    pub control_period_s: f64,
}

fn meta_struct(m: &Meta) -> Result<MatVariable> {
    let mut s: IndexMap<String, MatVariable> = IndexMap::new();
    let dn: Vec<String> = m.dampers.iter().map(|d| d.0.clone()).collect();
    if let Some(n) = names(&dn) {
        s.insert("damper_names".into(), n);
    }
    s.insert(
        "damper_x_m".into(),
        column(m.dampers.iter().map(|d| d.1).collect())?,
    );
    s.insert(
        "damper_y_m".into(),
        column(m.dampers.iter().map(|d| d.2).collect())?,
    );
    s.insert(
        "damper_stiffness_n_per_m".into(),
        column(m.dampers.iter().map(|d| d.3).collect())?,
    );
    let mn: Vec<String> = m.mounts.iter().map(|d| d.0.clone()).collect();
    if let Some(n) = names(&mn) {
        s.insert("mount_names".into(), n);
    }
    s.insert(
        "mount_x_m".into(),
        column(m.mounts.iter().map(|d| d.1).collect())?,
    );
    s.insert(
        "mount_y_m".into(),
        column(m.mounts.iter().map(|d| d.2).collect())?,
    );
    s.insert(
        "mount_stiffness_n_per_m".into(),
        column(m.mounts.iter().map(|d| d.3).collect())?,
    );
    s.insert(
        "mount_damping_n_s_per_m".into(),
        column(m.mounts.iter().map(|d| d.4).collect())?,
    );
    s.insert("integration_step_s".into(), scalar(m.integration_step_s)?);
    s.insert("control_period_s".into(), scalar(m.control_period_s)?);
    s.insert(
        "mount_signal".into(),
        MatVariable::from(
            "at (x, y) on the body: z + x*theta + y*phi, likewise for velocity and acceleration",
        ),
    );
    Ok(MatVariable::Structure(Structure::new(s)))
}

/// Writes the file: a temporary file beside the target, read back, then renamed into place
/// (matrw writes in place and does not report every write error).
pub fn write(
    path: &Path,
    controller: &str,
    meta: &Meta,
    reports: &[ScenarioReport],
    traces: &[(MemoryTrace, MemoryTrace)],
) -> Result<()> {
    let mut mat = MatFile::new();
    mat.insert("meta", meta_struct(meta)?);
    let damper_names: Vec<String> = meta.dampers.iter().map(|d| d.0.clone()).collect();
    mat.insert(
        "mrtune_version",
        MatVariable::from(env!("CARGO_PKG_VERSION")),
    );
    mat.insert("controller", MatVariable::from(controller));
    mat.insert(
        "frequencies_hz",
        column(reports.iter().map(|r| r.frequency_hz).collect())?,
    );
    for (k, (r, (c, p))) in reports.iter().zip(traces).enumerate() {
        let n = c.t.len().min(p.t.len());
        let acc = |tr: &MemoryTrace, d: usize| tr.acc[..n].iter().map(|a| a[d]).collect::<Vec<_>>();
        let mut s: IndexMap<String, MatVariable> = IndexMap::new();
        s.insert("frequency_hz".into(), scalar(r.frequency_hz)?);
        s.insert("t_s".into(), column(c.t[..n].to_vec())?);
        s.insert("z_acc_m_s2".into(), column(acc(c, 0))?);
        s.insert("theta_acc_rad_s2".into(), column(acc(c, 1))?);
        s.insert("phi_acc_rad_s2".into(), column(acc(c, 2))?);
        s.insert("passive_z_acc_m_s2".into(), column(acc(p, 0))?);
        s.insert("passive_theta_acc_rad_s2".into(), column(acc(p, 1))?);
        s.insert("passive_phi_acc_rad_s2".into(), column(acc(p, 2))?);
        if let Some(names) = names(&damper_names) {
            // the columns of the per-damper matrices, in order
            s.insert("damper_names".into(), names);
        }
        s.insert("current_a".into(), matrix(&c.i[..n.min(c.i.len())])?);
        s.insert(
            "current_command_a".into(),
            matrix(&c.i_cmd[..n.min(c.i_cmd.len())])?,
        );
        s.insert(
            "force_demand_n".into(),
            matrix(&c.f_des[..n.min(c.f_des.len())])?,
        );
        s.insert("damper_force_n".into(), matrix(&c.f[..n.min(c.f.len())])?);
        s.insert(
            "transmitted_force_n".into(),
            matrix(&c.ft[..n.min(c.ft.len())])?,
        );
        s.insert(
            "passive_transmitted_force_n".into(),
            matrix(&p.ft[..n.min(p.ft.len())])?,
        );
        s.insert(
            "ft_total_n".into(),
            column(c.ft_total[..n.min(c.ft_total.len())].to_vec())?,
        );
        s.insert(
            "passive_ft_total_n".into(),
            column(p.ft_total[..n.min(p.ft_total.len())].to_vec())?,
        );
        s.insert("rms".into(), column(r.rms.to_array().to_vec())?);
        s.insert("peak".into(), column(r.peak.to_array().to_vec())?);
        s.insert(
            "passive_rms".into(),
            column(r.passive_rms.to_array().to_vec())?,
        );
        s.insert(
            "passive_peak".into(),
            column(r.passive_peak.to_array().to_vec())?,
        );
        s.insert(
            "rms_reduction_pct".into(),
            column(r.rms_reduction_pct.to_array().to_vec())?,
        );
        s.insert("mean_current_a".into(), scalar(r.mean_current_a)?);
        s.insert(
            "transmitted_force_rms_n".into(),
            scalar(r.transmitted_force_rms_n)?,
        );
        s.insert(
            "passive_transmitted_force_rms_n".into(),
            scalar(r.passive_transmitted_force_rms_n)?,
        );
        mat.insert(
            &format!("scenario_{}", k + 1),
            MatVariable::Structure(Structure::new(s)),
        );
    }
    let name = path
        .file_name()
        .map_or("out.mat".into(), |n| n.to_string_lossy().into_owned());
    let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
    let tmp_s = tmp
        .to_str()
        .ok_or_else(|| anyhow!("the path {} is not UTF-8", path.display()))?
        .to_string();
    let written = contained(|| matrw::save_matfile_v7(&tmp_s, mat, true))
        .and_then(|r| r.map_err(|e| anyhow!("{e:?}")))
        .and_then(|_| {
            contained(|| matrw::load_matfile(&tmp_s))
                .and_then(|r| r.map(|_| ()).map_err(|e| anyhow!("{e:?}")))
        })
        .and_then(|_| std::fs::rename(&tmp, path).map_err(anyhow::Error::from));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written.map_err(|e| anyhow!("cannot write {}: {e}", path.display()))
}

/// Runs a third-party writer or reader that may panic on an I/O failure (matrw unwraps some
/// of its writes: a full disk panicked inside it) and turns the panic into an error, without
/// the panic message on stderr.
fn contained<R>(f: impl FnOnce() -> R) -> Result<R> {
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    std::panic::set_hook(hook);
    r.map_err(|p| {
        let what = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "the MAT-file writer failed".into());
        anyhow!("{what}")
    })
}
