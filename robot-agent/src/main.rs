//! `aros-agent`: the onboard agent's command line.
//!
//! * `aros-agent ocp` reads NMPC problems as JSON lines on stdin and writes
//!   solutions as JSON lines on stdout.
//! * `aros-agent demo` runs the controllers in closed loop on the nominal model.

use aros_agent::cli::{demo, ocp};
use aros_agent::control::ControllerKind;
use aros_agent::geometry::Pose;
use clap::{Parser, Subcommand};
use std::io::{BufRead, Write};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "aros-agent", version, about = "AROS onboard agent")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Solve NMPC optimal control problems, one JSON object per stdin line.
    Ocp,
    /// Run controllers in closed loop on the nominal kinematic model.
    Demo {
        /// Controller name, or `all`.
        #[arg(long, default_value = "all")]
        controller: String,
        /// line, circle or figure8.
        #[arg(long, default_value = "figure8")]
        trajectory: String,
        /// Duration [s].
        #[arg(long, default_value_t = 30.0)]
        duration: f64,
        /// Initial lateral offset [m].
        #[arg(long, default_value_t = 0.5)]
        offset_y: f64,
        /// Initial heading offset [rad].
        #[arg(long, default_value_t = 0.3)]
        offset_theta: f64,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

fn run_ocp() -> ExitCode {
    let stdin = std::io::stdin();
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    for line in stdin.lock().lines() {
        let line = match line {
            Ok(l) => l,
            Err(e) => {
                eprintln!("aros-agent ocp: cannot read standard input: {e}");
                return ExitCode::FAILURE;
            }
        };
        if line.trim().is_empty() {
            continue;
        }
        let reply = ocp::handle_line(&line);
        let text = serde_json::to_string(&reply)
            .unwrap_or_else(|e| format!("{{\"error\":\"cannot encode solution: {e}\"}}"));
        if writeln!(out, "{text}").and_then(|_| out.flush()).is_err() {
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Ocp => run_ocp(),
        Command::Demo {
            controller,
            trajectory,
            duration,
            offset_y,
            offset_theta,
            json,
        } => {
            let kinds: Vec<ControllerKind> = if controller == "all" {
                ControllerKind::ALL.to_vec()
            } else {
                match controller.parse() {
                    Ok(k) => vec![k],
                    Err(e) => {
                        eprintln!("aros-agent demo: {e}");
                        return ExitCode::from(2);
                    }
                }
            };
            if !(duration.is_finite() && duration > 0.0 && duration <= 3600.0) {
                eprintln!("aros-agent demo: --duration must be in (0, 3600] s, got {duration}");
                return ExitCode::from(2);
            }
            match demo::run_demo(
                &kinds,
                &trajectory,
                duration,
                Pose::new(0.0, offset_y, offset_theta),
            ) {
                Err(e) => {
                    eprintln!("aros-agent demo: {e}");
                    ExitCode::from(2)
                }
                Ok(rows) if json => {
                    println!(
                        "{}",
                        serde_json::to_string_pretty(&rows).unwrap_or_default()
                    );
                    ExitCode::SUCCESS
                }
                Ok(rows) => {
                    println!("closed loop on the nominal model, {trajectory}, {duration} s, start offset y={offset_y} m θ={offset_theta} rad");
                    println!(
                        "{:<8} {:>12} {:>12} {:>7} {:>7} {:>8} {:>11} {:>9}",
                        "ctrl",
                        "final |e_p|",
                        "final |θe|",
                        "max|v|",
                        "max|ω|",
                        "failures",
                        "median µs",
                        "p99 µs"
                    );
                    for r in rows {
                        println!(
                            "{:<8} {:>10.5} m {:>8.5} rad {:>7.3} {:>7.3} {:>8} {:>11.1} {:>9.1}",
                            r.controller,
                            r.final_position_error_m,
                            r.final_heading_error_rad,
                            r.max_abs_v,
                            r.max_abs_omega,
                            r.non_nominal_steps,
                            r.median_step_us,
                            r.p99_step_us
                        );
                    }
                    ExitCode::SUCCESS
                }
            }
        }
    }
}
