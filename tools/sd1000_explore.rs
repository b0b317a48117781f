//! Developer exploration behind docs/fitting.md: Spencer's published damper and Spencer fits of
//! the SD-1000 record (`../shared/data/sd1000/ranran_50_train.csv`, run from the repository
//! root), trained on its first 75 % and scored on the rest, with the sub-step convergence and a
//! synthetic rest at the end.
//!
//! `cargo run --release --features dev --example sd1000_explore -- [EVALUATIONS] [nfree]`, with `CUTOFF=Hz`
//! (the acceleration's derivation, default 50) and `REST=N` (pin the rest force) in the
//! environment.
use mrtune::fit::data::{parse_record, ReadOptions};
use mrtune::fit::predict::{score_damper, Drive};
use mrtune::fit::spencer::{self, BoucWenFit};
use mrtune::ga::Quiet;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let text = std::fs::read_to_string("../shared/data/sd1000/ranran_50_train.csv").unwrap();
    let cutoff: f64 = std::env::var("CUTOFF")
        .ok()
        .map(|c| c.parse().unwrap())
        .unwrap_or(50.0);
    let ds = parse_record(
        &text,
        &ReadOptions {
            i_max_a: Some(2.5),
            cutoff_hz: cutoff,
            ..Default::default()
        },
    )
    .unwrap();
    let s = &ds.samples;
    println!(
        "{} samples, {} clamped, {:?}",
        s.len(),
        ds.clamped,
        ds.columns
    );
    let split = (s.len() as f64 * 0.75) as usize;
    let (tr, va) = s.split_at(split);
    // published
    let (g, start) = spencer::genes(
        tr,
        &BoucWenFit {
            n: Some(2.0),
            coil_lag_per_s: Some(190.0),
            ..Default::default()
        },
    );
    let _ = g;
    let mut pub_ = spencer::SD1000.to_vec();
    pub_.truncate(15);
    pub_[13] = -160.0;
    let d = spencer::damper_of(&pub_, 1.0, 2.5, None);
    let t0 = std::time::Instant::now();
    let (sc, _) = score_damper(&d, tr).unwrap();
    println!(
        "published on train: rms {:.1} r2 {:.3} ({:?})",
        sc.rms_error_n,
        sc.r2,
        t0.elapsed()
    );
    let (sc2, _) = score_damper(&d, va).unwrap();
    println!(
        "published on val: rms {:.1} r2 {:.3}",
        sc2.rms_error_n, sc2.r2
    );
    // convergence in the step factor
    let m = mrtune::model::DamperModel::from(&d.model);
    for f in [2.0, 1.0, 0.5, 0.25] {
        let dr = Drive {
            step_factor: f,
            ..Drive::of(&d)
        };
        let t0 = std::time::Instant::now();
        let r = mrtune::fit::predict::rms_error(&m, &dr, tr).unwrap();
        println!("step factor {f}: rms {r:.4} ({:?})", t0.elapsed());
    }
    let _ = start;
    let evals: u64 = args.get(1).map(|a| a.parse().unwrap()).unwrap_or(1500);
    let nfree = args.get(2).map(|a| a == "nfree").unwrap_or(false);
    let rest: Option<f64> = std::env::var("REST").ok().map(|c| c.parse().unwrap());
    let f = BoucWenFit {
        rest_force_n: rest,
        n: if nfree { None } else { Some(2.0) },
        max_evaluations: evals,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let r = spencer::fit(tr, &f, 2.5, &mut Quiet).unwrap();
    println!(
        "fit: {:.1} N train in {:?}, {} evals",
        r.result.best.eval.cost,
        t0.elapsed(),
        r.result.evaluations
    );
    let (sc3, _) = score_damper(&r.damper, va).unwrap();
    println!("fit on val: rms {:.1} r2 {:.3}", sc3.rms_error_n, sc3.r2);
    println!("{}", toml::to_string(&r.damper).unwrap());
    // synthetic rest: the validation part, then 3.5 s at its last position, command as recorded
    let mut tail: Vec<_> = va.to_vec();
    let last = *tail.last().unwrap();
    let dt = 1.0 / 3004.8;
    for k in 1..10500 {
        let mut x = last;
        x.t = last.t + k as f64 * dt;
        x.v = 0.0;
        x.a = 0.0;
        x.current = if (k / 1500) % 2 == 0 { 0.0 } else { 2.25 };
        x.force = -160.0;
        tail.push(x);
    }
    let m = mrtune::model::DamperModel::from(&r.damper.model);
    let p = mrtune::fit::predict::predict(&m, &Drive::of(&r.damper), &tail).unwrap();
    for k in [0usize, 1000, 3000, 6000, 10000] {
        println!(
            "rest +{:.2} s: predicted {:.1} N (x = {:.4} m)",
            k as f64 * dt,
            p[va.len() + k - 1],
            last.x
        );
    }
}
