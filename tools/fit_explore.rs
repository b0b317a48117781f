//! Explores fit quality (used to choose honest test bounds).
use mrtune::config::*;
use mrtune::fit::{models::*, rig::*};
use mrtune::ga::Quiet;
fn main() {
    let mut cfg = RigTestConfig::default();
    let t = std::time::Instant::now();
    let s = characterize(&cfg);
    println!("BW data: {} samples in {:?}", s.len(), t.elapsed());
    let ls = fit_polynomial_ls(&s);
    let d = DamperConfig {
        i_max_a: 1.5,
        slew_limit_a_per_s: None,
        coil_lag_per_s: 190.0,
        test_machine: Default::default(),
        model: DamperModelConfig::Polynomial(ls.clone()),
    };
    let (r, _) = report(&d, &s, "polynomial", "ls").unwrap();
    println!(
        "LS poly on BW: rms {:.3} max {:.3} r2 {:.5}",
        r.fit.rms_error_n, r.fit.max_error_n, r.fit.r2
    );
    for p in &r.fit.per_current {
        println!(
            "  {:.2} A rms {:.2} N ({:.1}%) max {:.2}",
            p.current_a, p.rms_error_n, p.rms_error_pct, p.max_error_n
        );
    }
    let vl = velocity_range(&s);
    let jp = joint_ls_rms(&s, true, vl);
    let jn = joint_ls_rms(&s, false, vl);
    let t = std::time::Instant::now();
    let g = fit_polynomial_ga(&s, 1, 80, 400, &mut Quiet);
    println!(
        "GA poly: best rms {:?} vs joint LS {jp:.4} {jn:.4}; evals {} in {:?}",
        g.best_rms,
        g.evaluations,
        t.elapsed()
    );
    // Bouc-Wen GA on reduced data
    cfg.currents_a = vec![0.0, 0.75, 1.5];
    cfg.cycles = 2;
    cfg.sample_rate_hz = 1000.0;
    let s2 = characterize(&cfg);
    let t = std::time::Instant::now();
    let b = fit_bouc_wen_ga(&s2, 1, 40, 60, &mut Quiet);
    let frms = (s2.iter().map(|x| x.force * x.force).sum::<f64>() / s2.len() as f64).sqrt();
    println!(
        "BW GA: rms {:?} (force rms {frms:.2}) evals {} in {:?}",
        b.best_rms,
        b.evaluations,
        t.elapsed()
    );
    let hp = fit_hard_point(&s).unwrap();
    let d = DamperConfig {
        i_max_a: 1.5,
        slew_limit_a_per_s: None,
        coil_lag_per_s: 190.0,
        test_machine: Default::default(),
        model: DamperModelConfig::HardPoint(hp),
    };
    let (r, _) = report(&d, &s, "hard-point", "ls").unwrap();
    println!(
        "HP on BW: rms {:.3} max {:.3} r2 {:.5}",
        r.fit.rms_error_n, r.fit.max_error_n, r.fit.r2
    );
}
