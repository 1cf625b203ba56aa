//! `aros-agent trial` and `aros-agent compare`: field trials against the
//! mock motors, the paper's tables, JSON and CSV/SVG output.
//!
//! `compare` runs every controller × seed on the same path, in parallel
//! across cores, with a progress bar on stderr. With several seeds every
//! number is the mean over seeds (± the standard deviation in the JSON and
//! the figures).

use crate::control::params::Variant;
use crate::control::{ControllerKind, ControllerParams};
use crate::metrics::{improvement_pct, TrialMetrics};
use crate::orchard::Path;
use crate::trial::{run_trial_on, TrialConfig, TrialResult};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use serde_json::{json, Value};
use std::collections::VecDeque;
use std::sync::Mutex;

/// Runs `configs` on `path` on all cores; results in input order.
pub fn run_parallel(configs: Vec<TrialConfig>, path: &Path, show_progress: bool) -> Result<Vec<TrialResult>, crate::control::ParamError> {
    let n = configs.len();
    let bar = if show_progress { ProgressBar::new(n as u64 * 1000) } else { ProgressBar::hidden() };
    bar.set_style(ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {percent:>3}% {msg}").unwrap_or_else(|_| ProgressStyle::default_bar()));
    bar.set_message(format!("{n} trials"));
    let queue = Mutex::new(configs.into_iter().enumerate().collect::<VecDeque<_>>());
    let results: Mutex<Vec<Option<Result<TrialResult, crate::control::ParamError>>>> = Mutex::new((0..n).map(|_| None).collect());
    let workers = std::thread::available_parallelism().map(|p| p.get()).unwrap_or(2).min(n.max(1));
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| loop {
                let Some((i, cfg)) = queue.lock().expect("queue lock").pop_front() else {
                    break;
                };
                let mut done = 0u64;
                let r = run_trial_on(&cfg, path, &mut |f| {
                    let now = (f * 1000.0) as u64;
                    if now > done {
                        bar.inc(now - done);
                        done = now;
                    }
                });
                results.lock().expect("results lock")[i] = Some(r);
            });
        }
    });
    bar.finish_and_clear();
    results.into_inner().expect("results lock").into_iter().map(|r| r.expect("every job ran")).collect()
}

/// Mean and standard deviation of metrics over seeds, as JSON trees.
fn mean_std(ms: &[TrialMetrics]) -> (Value, Value) {
    let vals: Vec<Value> = ms.iter().map(|m| serde_json::to_value(m).unwrap_or(Value::Null)).collect();
    fn walk(vs: &[&Value], std: bool) -> Value {
        match vs.first() {
            Some(Value::Object(o)) => Value::Object(o.keys().map(|k| (k.clone(), walk(&vs.iter().map(|v| &v[k]).collect::<Vec<_>>(), std))).collect()),
            // Element by element (e.g. `by_segment.turn_share`).
            Some(Value::Array(a)) => Value::Array((0..a.len()).map(|i| walk(&vs.iter().map(|v| &v[i]).collect::<Vec<_>>(), std)).collect()),
            Some(Value::Number(_)) => {
                let xs: Vec<f64> = vs.iter().filter_map(|v| v.as_f64()).collect();
                let n = xs.len().max(1) as f64;
                let mean = xs.iter().sum::<f64>() / n;
                let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
                json!(if std { var.sqrt() } else { mean })
            }
            Some(v) => (*v).clone(),
            None => Value::Null,
        }
    }
    let refs: Vec<&Value> = vals.iter().collect();
    (walk(&refs, false), walk(&refs, true))
}

/// Per-controller summary over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct ControllerSummary {
    pub controller: String,
    pub mean: Value,
    pub std: Value,
}

pub fn summarize(results: &[TrialResult], kinds: &[ControllerKind]) -> Vec<ControllerSummary> {
    kinds
        .iter()
        .map(|k| {
            let ms: Vec<TrialMetrics> = results.iter().filter(|r| r.controller == k.name()).map(|r| r.metrics).collect();
            let (mean, std) = mean_std(&ms);
            ControllerSummary { controller: k.name().to_string(), mean, std }
        })
        .collect()
}

/// The summary of runs under one `label` that is not a controller's name
/// (a bag's, `aros-agent metrics`).
pub fn summary_of(label: &str, ms: &[TrialMetrics]) -> ControllerSummary {
    let (mean, std) = mean_std(ms);
    ControllerSummary { controller: label.to_string(), mean, std }
}

fn f(v: &Value, path: &[&str]) -> f64 {
    path.iter().fold(v, |v, k| &v[*k]).as_f64().unwrap_or(f64::NAN)
}

/// The JSON document of `--json`.
pub fn json_document(summaries: &[ControllerSummary], seeds: usize, cfg: &TrialConfig, path: &Path) -> Value {
    let baseline = summaries.iter().find(|s| s.controller == "pd");
    let mut ctrls = serde_json::Map::new();
    for s in summaries {
        let m = &s.mean;
        let mut o = json!({
            "rmse": m["rmse"], "rmse_truth": m["rmse_truth"],
            "iac": m["iac"],
            "tturn": m["tturn"], "tturn_truth": m["tturn_truth"],
            "by_segment": m["by_segment"],
            "localization": m["localization"],
            "cross_track": m["cross_track"], "cross_track_truth": m["cross_track_truth"],
            "max_errors": m["max_errors"], "solver": m["solver"],
            "duration_s": m["duration_s"],
            "std": s.std,
        });
        if let Some(b) = baseline {
            o["improvement_over_pd_pct"] = json!({
                "rmse_sum": improvement_pct(f(&b.mean, &["rmse", "sum"]), f(m, &["rmse", "sum"])),
                "iac_sum": improvement_pct(f(&b.mean, &["iac", "sum"]), f(m, &["iac", "sum"])),
            });
        }
        ctrls.insert(s.controller.clone(), o);
    }
    json!({
        "seeds": seeds,
        "terrain": cfg.terrain,
        "plant": cfg.plant,
        "path": {"duration_s": path.duration(), "length_m": path.length()},
        "controllers": ctrls,
    })
}

/// The paper's tables as text: Table 2, Table 3, the T-turn analysis,
/// localization and solver time, with improvements over PD.
pub fn tables(summaries: &[ControllerSummary], seeds: usize) -> String {
    let mut out = String::new();
    let b = summaries.iter().find(|s| s.controller == "pd").map(|s| s.mean.clone());
    let imp = |m: &Value, key: &str| b.as_ref().map(|b| improvement_pct(f(b, &[key, "sum"]), f(m, &[key, "sum"]))).unwrap_or(f64::NAN);
    let note = if seeds > 1 { format!(" (mean of {seeds} seeds)") } else { String::new() };
    out += &format!("Table 2: RMSE against the EKF estimate{note}\n");
    out += &format!("{:<8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>10}\n", "", "x", "y", "θ", "v", "ω", "sum", "vs PD");
    for s in summaries {
        let m = &s.mean;
        let r = |k| f(m, &["rmse", k]);
        out += &format!(
            "{:<8} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>9.2}%\n",
            s.controller.to_uppercase(),
            r("x"),
            r("y"),
            r("theta"),
            r("v"),
            r("omega"),
            r("sum"),
            imp(m, "rmse")
        );
    }
    out += &format!("\nTable 3: IAC{note}\n{:<8} {:>10} {:>10} {:>10} {:>10}\n", "", "v", "ω", "sum", "vs PD");
    for s in summaries {
        let m = &s.mean;
        out += &format!(
            "{:<8} {:>10.2} {:>10.2} {:>10.2} {:>9.2}%\n",
            s.controller.to_uppercase(),
            f(m, &["iac", "v"]),
            f(m, &["iac", "omega"]),
            f(m, &["iac", "sum"]),
            imp(m, "iac")
        );
    }
    out += &format!("\nT-turns: RMSE sum over small and large T-turn sections{note}\n{:<8} {:>10} {:>10} {:>12}\n", "", "small", "large", "large worse");
    for s in summaries {
        let m = &s.mean;
        out += &format!(
            "{:<8} {:>10.4} {:>10.4} {:>11.2}%\n",
            s.controller.to_uppercase(),
            f(m, &["tturn", "small"]),
            f(m, &["tturn", "large"]),
            f(m, &["tturn", "change_pct"])
        );
    }
    out += &format!(
        "\nGround truth, localization and solver{note}\n{:<8} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}\n",
        "", "RMSE sum", "xtrack rms", "xtrack max", "EKF rms", "EKF RTK", "solve p50"
    );
    for s in summaries {
        let m = &s.mean;
        out += &format!(
            "{:<8} {:>10.4} {:>9.3}m {:>9.3}m {:>9.3}m {:>9.3}m {:>8.0}µs\n",
            s.controller.to_uppercase(),
            f(m, &["rmse_truth", "sum"]),
            f(m, &["cross_track_truth", "rms_m"]),
            f(m, &["cross_track_truth", "max_abs_m"]),
            f(m, &["localization", "position_rms_m"]),
            f(m, &["localization", "position_rms_rtk_m"]),
            f(m, &["solver", "median_us"])
        );
    }
    out
}

/// Builds one config per controller × seed from a template.
/// Every controller × seed; a controller without `params` runs the
/// `variant`'s preset.
pub fn configs_for(template: &TrialConfig, kinds: &[ControllerKind], seeds: &[u64], params: Option<&ControllerParams>, variant: Variant) -> Vec<TrialConfig> {
    let mut v = Vec::new();
    for &k in kinds {
        for &seed in seeds {
            let controller = params.filter(|p| p.kind() == k).cloned().unwrap_or_else(|| ControllerParams::preset(k, variant));
            v.push(TrialConfig { controller, seed, ..template.clone() });
        }
    }
    v
}
