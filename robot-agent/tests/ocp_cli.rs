//! `aros-agent ocp` as a user runs it: JSON lines in, JSON lines out; a bad
//! line gets an error line and the next line is still solved.

use std::io::Write;
use std::process::{Command, Stdio};

fn run(input: &str) -> Vec<serde_json::Value> {
    let mut child =
        Command::new(env!("CARGO_BIN_EXE_aros-agent")).arg("ocp").stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

fn straight_line_request(theta_offset: f64) -> serde_json::Value {
    let states: Vec<_> = (0..=10).map(|k| serde_json::json!([0.1 * k as f64, 0.0, theta_offset])).collect();
    serde_json::json!({
        "horizon": 10, "dt": 0.2,
        "weights": {"q": [1, 1, 1.3], "r": [0.5, 0.5], "p": [1, 1, 1.3]},
        "limits": {"v_max": 1, "w_max": 1},
        "state": [0.0, 0.3, 0.0],
        "reference": {"states": states, "inputs": vec![[0.5, 0.0]; 10]},
        "comment": "unknown fields are ignored"
    })
}

#[test]
fn solves_each_line_and_survives_bad_ones() {
    let good = straight_line_request(0.0).to_string();
    let wrapped = straight_line_request(4.0 * std::f64::consts::PI).to_string();
    let mut short = straight_line_request(0.0);
    short["reference"]["inputs"] = serde_json::json!([[0.5, 0.0]]);
    let mut neg = straight_line_request(0.0);
    neg["weights"]["r"] = serde_json::json!([0.5, -1.0]);
    let input = format!("{good}\nthis is not json\n{}\n\n{}\n{wrapped}\n", short, neg);
    let out = run(&input);
    assert_eq!(out.len(), 5, "{out:?}");
    assert_eq!(out[0]["status"], "converged");
    assert_eq!(out[0]["inputs"].as_array().unwrap().len(), 10);
    assert_eq!(out[0]["states"].as_array().unwrap().len(), 11);
    assert!(out[0]["cost"].as_f64().unwrap() > 0.0 && out[0]["solve_us"].as_f64().unwrap() > 0.0);
    assert!(out[0]["iterations"].as_u64().unwrap() >= 1);
    assert!(out[1]["error"].as_str().unwrap().contains("invalid OCP request"));
    assert!(out[2]["error"].as_str().unwrap().contains("reference.inputs"), "{}", out[2]);
    assert!(out[3]["error"].as_str().unwrap().contains("weights.r"), "{}", out[3]);
    // Two full turns in the reference heading change nothing.
    assert!((out[4]["cost"].as_f64().unwrap() - out[0]["cost"].as_f64().unwrap()).abs() < 1e-9);
    // The robot starts 0.3 m left of the line: it steers right first.
    assert!(out[0]["inputs"][0][1].as_f64().unwrap() < 0.0);
}
