//! `aros-agent trial` and `compare` as a user runs them.

use std::process::Command;

fn agent(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_aros-agent")).args(args).output().unwrap()
}

#[test]
fn compare_json_has_every_metric_for_every_controller() {
    let scratch = tempfile::Builder::new().prefix("aros-compare-").tempdir().unwrap();
    let dir = scratch.path();
    let out = agent(&["compare", "--controllers", "pd,nmpc", "--duration", "120", "--seeds", "2", "--json", "--out", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["seeds"], 2);
    for c in ["pd", "nmpc"] {
        let m = &doc["controllers"][c];
        for k in ["x", "y", "theta", "v", "omega", "sum"] {
            assert!(m["rmse"][k].as_f64().unwrap() > 0.0, "{c} rmse.{k}");
        }
        for k in ["v", "omega", "sum"] {
            assert!(m["iac"][k].as_f64().unwrap() > 0.0, "{c} iac.{k}");
        }
        for k in ["small", "large", "change_pct"] {
            assert!(m["tturn"][k].is_number(), "{c} tturn.{k}");
        }
        assert!(m["localization"]["position_rms_m"].as_f64().unwrap() < 0.5);
        assert!(m["duration_s"].as_f64().unwrap() > 100.0);
        assert!(m["std"]["rmse"]["sum"].is_number());
    }
    assert_eq!(doc["controllers"]["pd"]["improvement_over_pd_pct"]["rmse_sum"], 0.0);
    for f in ["pd_seed1.csv", "nmpc_seed2.csv", "tracking_error.svg", "xy_paths.svg", "control_inputs.svg"] {
        let p = dir.join(f);
        assert!(std::fs::metadata(&p).map(|m| m.len() > 1000).unwrap_or(false), "{} missing", p.display());
    }
    let svg = std::fs::read_to_string(dir.join("xy_paths.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("NMPC"));
}

#[test]
fn trial_prints_the_tables_and_refuses_bad_arguments() {
    let out = agent(&["trial", "--controller", "clf", "--duration", "60", "--terrain", "firm", "--plant", "icr"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("Table 2") && text.contains("Table 3") && text.contains("T-turns") && text.contains("CLF"));
    let bad = agent(&["trial", "--controller", "lqr"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown controller `lqr`"));
    let bad = agent(&["trial", "--controller", "smc", "--params", "{\"lambda_y\": 2}"]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("lambda_y"));
    let bad = agent(&["trial", "--controller", "pd", "--terrain", "ice"]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("ice"));
}

#[test]
fn the_variant_and_the_disturbance_are_chosen_checked_and_reported() {
    let out = agent(&[
        "compare",
        "--controllers",
        "pd",
        "--duration",
        "60",
        "--json",
        "--variant",
        "paper",
        "--disturbance",
        r#"{"friction": 0.8, "gnss_fixed_sigma": 0.02}"#,
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["variant"], "paper");
    assert_eq!((doc["disturbance"]["friction"].as_f64(), doc["disturbance"]["rolling"].as_f64()), (Some(0.8), Some(1.0)));
    // The paper's PD differs from today's: no feed-forward, so it lags more.
    let improved = agent(&["compare", "--controllers", "pd", "--duration", "60", "--json", "--disturbance", r#"{"friction": 0.8, "gnss_fixed_sigma": 0.02}"#]);
    let improved: serde_json::Value = serde_json::from_slice(&improved.stdout).unwrap();
    assert_eq!(improved["variant"], "improved");
    let x = |d: &serde_json::Value| d["controllers"]["pd"]["rmse"]["x"].as_f64().unwrap();
    assert!(x(&doc) > x(&improved), "paper PD x RMSE {} vs improved {}", x(&doc), x(&improved));
    for (arg, named) in [(r#"{"gnss_fixed_sigma": 0.5}"#, "gnss_fixed_sigma"), (r#"{"frction": 1}"#, "frction"), ("@/no/such/file", "/no/such/file")] {
        let bad = agent(&["compare", "--controllers", "pd", "--duration", "60", "--disturbance", arg]);
        assert!(!bad.status.success());
        let err = String::from_utf8_lossy(&bad.stderr);
        assert!(err.contains("--disturbance") && err.contains(named), "{arg}: {err}");
    }
    for (arg, named) in [(r#"{"turn_speed": 3}"#, "turn_speed"), (r#"{"turn_sped": 1}"#, "turn_sped"), ("[1]", "object")] {
        let bad = agent(&["compare", "--controllers", "pd", "--duration", "60", "--path-spec", arg]);
        let err = String::from_utf8_lossy(&bad.stderr);
        assert!(!bad.status.success() && err.contains("--path-spec") && err.contains(named), "{arg}: {err}");
    }
    let bad = agent(&["compare", "--controllers", "pd", "--duration", "60", "--variant", "best"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("paper or improved"));
}
