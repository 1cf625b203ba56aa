//! `aros-agent`: the onboard agent's command line.
//!
//! * `aros-agent ocp` reads NMPC problems as JSON lines on stdin and writes
//!   solutions as JSON lines on stdout.
//! * `aros-agent demo` runs the controllers in closed loop on the nominal model.
//! * `aros-agent trial` runs one field trial against the mock motors.
//! * `aros-agent compare` runs all six and prints the paper's tables.
//! * `aros-agent metrics BAG` prints the same tables for any ROS 2 bag.

use aros_agent::cli::{compare, config_file, credentials, demo, metrics, ocp, output, reestimate, run};
use aros_agent::control::ControllerKind;
use aros_agent::control::ControllerParams;
use aros_agent::geometry::Pose;
use aros_agent::orchard::Path;
use aros_agent::sim::{PlantKind, TerrainKind};
use aros_agent::trial::TrialConfig;
use clap::{Parser, Subcommand};
use std::io::{BufRead, Write};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "aros-agent", version, about = "AROS onboard agent")]
struct Cli {
    /// How log events are written to standard error: text or json (one
    /// object per line); levels from `RUST_LOG` (default info).
    #[arg(long, global = true, env = "AROS_LOG_FORMAT", value_enum, default_value = "text")]
    log_format: aros_agent::logging::LogFormat,
    #[command(subcommand)]
    command: Command,
}

/// Options shared by `trial` and `compare`.
#[derive(clap::Args, Clone)]
struct FieldArgs {
    /// Ground: firm, soft or snowmelt (the paper's March trial: soft).
    #[arg(long, default_value = "soft")]
    terrain: TerrainKind,
    /// Plant: dynamic (force-based) or icr (ICR-kinematic).
    #[arg(long, default_value = "dynamic")]
    plant: PlantKind,
    /// Target trial length [s] (the paper's: 1538).
    #[arg(long, default_value_t = 1538.0)]
    duration: f64,
    /// Write CSV time series and SVG figures into this directory.
    #[arg(long)]
    out: Option<std::path::PathBuf>,
    /// Print one JSON document instead of tables.
    #[arg(long)]
    json: bool,
    /// Controller variant: paper (the equations as printed, e.g. the PD
    /// without feed-forward) or improved (our choices).
    #[arg(long, default_value = "improved")]
    variant: aros_agent::control::params::Variant,
    /// The world's disturbances as a JSON object (`aros_agent::sim::disturbance`),
    /// e.g. '{"friction": 0.8, "gnss_fixed_sigma": 0.02}'; or @FILE.
    #[arg(long)]
    disturbance: Option<String>,
    /// Path generator overrides as a JSON object (`aros_agent::orchard::PathSpec`),
    /// e.g. the same-yaw-rate T-turns '{"turn_speed": 1.0, "max_yaw_rate": 0.5}'.
    #[arg(long)]
    path_spec: Option<String>,
}

/// `aros-agent run`'s flags (every one also a key of `--config`).
#[derive(clap::Args)]
struct RunArgs {
    /// Every flag below as a TOML key (`server = "https://…"`); flags
    /// and their environment variables override the file.
    #[arg(long, value_name = "FILE")]
    config: Option<std::path::PathBuf>,
    /// Server base URL: https://HOST (WSS), or http:// to this machine.
    #[arg(long)]
    server: String,
    /// The robot's token (from POST /api/v1/robots). Other local users
    /// can read it in `ps`: prefer --token-file, AROS_ROBOT_TOKEN or the
    /// systemd credential `aros-robot-token`.
    #[arg(long)]
    token: Option<String>,
    /// A file holding the robot's token.
    #[arg(long, env = "AROS_ROBOT_TOKEN_FILE", value_name = "FILE")]
    token_file: Option<std::path::PathBuf>,
    /// Trust this CA (PEM) for the server's certificate instead of the system's roots.
    #[arg(long, env = "AROS_CA", value_name = "FILE")]
    ca: Option<std::path::PathBuf>,
    /// Client certificate (PEM) for mutual TLS, with --client-key.
    #[arg(long, value_name = "FILE", requires = "client_key")]
    client_cert: Option<std::path::PathBuf>,
    /// The private key (PEM) of --client-cert.
    #[arg(long, value_name = "FILE", requires = "client_cert")]
    client_key: Option<std::path::PathBuf>,
    /// Send the token over http:// to a host that is not this machine
    /// (warned at every connect).
    #[arg(long)]
    allow_insecure: bool,
    /// Robot name reported in hello.
    #[arg(long, default_value = "aros")]
    name: String,
    /// The robot: sim (the mock robot) or ros2 (a ROS 2 base over DDS:
    /// /cmd_vel out; /odom, /imu/data, /fix in). `--motors` is the older name.
    #[arg(long, alias = "motors", default_value = "sim")]
    robot: String,
    /// Simulated seconds per wall second (the mock robot only; a real robot runs at 1).
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
    /// ROS 2 domain (ros2): 0 to 232.
    #[arg(long, env = "ROS_DOMAIN_ID")]
    ros_domain_id: Option<u16>,
    /// ROS 2 node name (ros2).
    #[arg(long, default_value = "aros_agent")]
    node_name: String,
    /// Remap a topic, ROS style: FROM:=TO, FROM a topic or a role
    /// (cmd_vel, odom, imu, fix, estimate), e.g. /odom:=/wheel/odometry. Repeatable.
    #[arg(long = "remap", short = 'r', value_name = "FROM:=TO")]
    remaps: Vec<String>,
    /// A JSON file of topic names by role, applied before --remap
    /// (`{"odom": "/wheel/odometry", "cmd_vel_stamped": true}`).
    #[arg(long, value_name = "FILE")]
    topics: Option<std::path::PathBuf>,
    /// Publish geometry_msgs/TwistStamped (frame base_link) on /cmd_vel instead of Twist.
    #[arg(long)]
    cmd_vel_stamped: bool,
    /// GGA straight from the RTK receiver instead of /fix:
    /// nmea+tcp://HOST:PORT or nmea+serial:///dev/ttyACM0?baud=115200.
    #[arg(long, value_name = "URL")]
    gnss: Option<String>,
    /// Where the simulated robot is parked when the agent starts:
    /// X,Y,THETA in the map frame (m, m, rad; default 0,0,0, the default
    /// orchard path's start). A real robot is wherever it is.
    #[arg(long, value_name = "X,Y,THETA", allow_hyphen_values = true)]
    initial_pose: Option<String>,
    /// Directory of the telemetry spool (survives agent restarts).
    #[arg(long, default_value = "./aros-spool")]
    spool: std::path::PathBuf,
    /// After a restart, end the trial that was running as `interrupted`
    /// instead of resuming it (the simulated world replays to where it was).
    #[arg(long)]
    no_resume: bool,
}

#[derive(Subcommand)]
enum Command {
    /// One field trial against the mock motors.
    Trial {
        #[arg(long)]
        controller: String,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Controller parameters as a JSON object of overrides of Table 1.
        #[arg(long)]
        params: Option<String>,
        #[command(flatten)]
        field: FieldArgs,
    },
    /// Connect to an aros-server and run the trials it starts, onboard.
    Run(Box<RunArgs>),
    /// All six controllers on the same path, in parallel, with the paper's tables.
    Compare {
        /// Seeds per controller; figures then show mean ± σ.
        #[arg(long, default_value_t = 1)]
        seeds: u64,
        /// Comma-separated controllers (default: all six).
        #[arg(long)]
        controllers: Option<String>,
        #[command(flatten)]
        field: FieldArgs,
    },
    /// The paper's metrics for a ROS 2 bag (an MCAP file, or a rosbag2
    /// directory of MCAP files) against a path, printed as `compare` does.
    Metrics {
        /// The bag: an .mcap file or a rosbag2 directory.
        bag: std::path::PathBuf,
        /// The path driven: AROS path JSON (`samples` and `segments`, or
        /// `GET /api/v1/paths/{id}?full=true`'s `points`).
        #[arg(long)]
        path: std::path::PathBuf,
        /// The pose: nav_msgs/msg/Odometry, geometry_msgs/msg/PoseStamped or
        /// PoseWithCovarianceStamped, in the path's frame.
        #[arg(long, default_value = "/aros/odometry")]
        pose_topic: String,
        /// The command: geometry_msgs/msg/Twist or TwistStamped.
        #[arg(long, default_value = "/cmd_vel")]
        cmd_topic: String,
        /// The simulator's truth, when the bag has it (Odometry).
        #[arg(long, default_value = "/aros/ground_truth")]
        truth_topic: String,
        /// The row's name in the tables.
        #[arg(long, default_value = "bag")]
        label: String,
        /// Print compare's JSON instead of the tables.
        #[arg(long)]
        json: bool,
    },
    /// Run the EKF again on a record's raw inputs (`/odom`, `/imu/data`,
    /// `/nmea_sentence` or `/fix`) with other noise settings, and print the
    /// record's metrics as recorded and as re-estimated.
    Reestimate {
        /// The bag: an AROS MCAP export (or any bag with those topics).
        bag: std::path::PathBuf,
        /// The path driven (as for `metrics`).
        #[arg(long)]
        path: std::path::PathBuf,
        /// The EKF's settings to change, a JSON object of its fields
        /// (`{"gnss_sigma_fixed": 0.05}`); the rest keep their defaults.
        #[arg(long)]
        ekf: Option<String>,
        /// The recorded estimate (as for `metrics`).
        #[arg(long, default_value = "/aros/odometry")]
        pose_topic: String,
        /// Print compare's JSON instead of the tables.
        #[arg(long)]
        json: bool,
    },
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
        let text = serde_json::to_string(&reply).unwrap_or_else(|e| format!("{{\"error\":\"cannot encode solution: {e}\"}}"));
        if writeln!(out, "{text}").and_then(|_| out.flush()).is_err() {
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}

/// `compare`'s JSON document for a bag's rows: no terrain or plant (a
/// bag's world is not AROS's to say), the bag and its sample count.
fn bag_document(summaries: &[compare::ControllerSummary], path: &Path, bag: &std::path::Path, samples: usize) -> serde_json::Value {
    let mut doc = compare::json_document(summaries, 1, &TrialConfig::default(), path);
    doc["terrain"] = serde_json::Value::Null;
    doc["plant"] = serde_json::Value::Null;
    doc["bag"] = bag.display().to_string().into();
    doc["samples"] = samples.into();
    doc
}

fn fail(msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("aros-agent: {msg}");
    ExitCode::from(2)
}

/// `--disturbance`: a JSON object, or `@FILE` holding one; checked against
/// each field's range.
fn parse_disturbance(arg: &str) -> Result<aros_agent::sim::disturbance::Disturbance, String> {
    let text = match arg.strip_prefix('@') {
        Some(file) => std::fs::read_to_string(file).map_err(|e| format!("--disturbance: cannot read {file}: {e}"))?,
        None => arg.to_string(),
    };
    let d: aros_agent::sim::disturbance::Disturbance = serde_json::from_str(&text).map_err(|e| format!("--disturbance: {e}"))?;
    d.validate().map_err(|e| format!("--disturbance: {e}"))?;
    Ok(d)
}

fn run_field(kinds: Vec<ControllerKind>, seeds: Vec<u64>, params: Option<ControllerParams>, field: FieldArgs) -> ExitCode {
    if !(field.duration.is_finite() && (10.0..=20000.0).contains(&field.duration)) {
        return fail(format!("--duration must be between 10 and 20000 s, got {}", field.duration));
    }
    let disturbance = match field.disturbance.as_deref().map(parse_disturbance).transpose() {
        Ok(d) => d.unwrap_or_default(),
        Err(e) => return fail(e),
    };
    let mut template = TrialConfig { terrain: field.terrain, plant: field.plant, disturbance, ..Default::default() };
    if let Some(text) = &field.path_spec {
        let mut spec = serde_json::to_value(&template.path).unwrap_or_default();
        match serde_json::from_str::<serde_json::Value>(text) {
            Ok(serde_json::Value::Object(o)) => o.into_iter().for_each(|(k, v)| spec[k] = v),
            Ok(other) => return fail(format!("--path-spec: expected a JSON object, got {other}")),
            Err(e) => return fail(format!("--path-spec: {e}")),
        }
        template.path = match serde_json::from_value(spec) {
            Ok(p) => p,
            Err(e) => return fail(format!("--path-spec: {e}")),
        };
    }
    template.path.target_duration = field.duration;
    if let Err(e) = template.path.validate() {
        return fail(format!("--path-spec: {e}"));
    }
    let path = Path::orchard(&template.orchard, &template.path);
    let configs = compare::configs_for(&template, &kinds, &seeds, params.as_ref(), field.variant);
    let show = !field.json && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let results = match compare::run_parallel(configs, &path, show) {
        Ok(r) => r,
        Err(e) => return fail(e),
    };
    if let Some(dir) = &field.out {
        if let Err(e) = output::write_csv(dir, &results) {
            return fail(format!("cannot write CSV to {}: {e}", dir.display()));
        }
        if let Err(e) = output::write_figures(dir, &results, &template.orchard) {
            return fail(format!("cannot write figures to {}: {e}", dir.display()));
        }
    }
    let summaries = compare::summarize(&results, &kinds);
    if field.json {
        let mut doc = compare::json_document(&summaries, seeds.len(), &template, &path);
        doc["variant"] = field.variant.name().into();
        doc["disturbance"] = serde_json::to_value(template.disturbance).unwrap_or_default();
        doc["path_spec"] = serde_json::to_value(&template.path).unwrap_or_default();
        println!("{}", serde_json::to_string_pretty(&doc).unwrap_or_default());
    } else {
        println!(
            "{} ({} variant) on {:?} ground, {:?} plant: path {:.0} m, {:.0} s, {} seed(s)\n",
            kinds.iter().map(|k| k.name()).collect::<Vec<_>>().join(", "),
            field.variant,
            field.terrain,
            field.plant,
            path.length(),
            path.duration(),
            seeds.len()
        );
        print!("{}", compare::tables(&summaries, seeds.len()));
        if let Some(dir) = &field.out {
            println!("\nCSV and SVG figures written to {}", dir.display());
        }
    }
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    let args = match config_file::expand(std::env::args_os().collect(), &<Cli as clap::CommandFactory>::command(), |k| std::env::var_os(k).is_some()) {
        Ok(a) => a,
        Err(e) => return fail(e),
    };
    let cli = Cli::parse_from(args);
    aros_agent::logging::init(cli.log_format);
    match cli.command {
        Command::Ocp => run_ocp(),
        Command::Metrics { bag, path, pose_topic, cmd_topic, truth_topic, label, json } => {
            let topics = metrics::Topics { pose: pose_topic, cmd: cmd_topic, truth: truth_topic, ..Default::default() };
            let result = metrics::load_path(&path).and_then(|p| {
                let b = aros_agent::bag::Bag::open(&bag)?;
                metrics::bag_metrics(&b, &p, &topics).map(|(r, m)| (p, r, m))
            });
            let (p, records, m) = match result {
                Ok(x) => x,
                Err(e) => return fail(e),
            };
            let summaries = vec![compare::summary_of(&label, &[m])];
            if json {
                let doc = bag_document(&summaries, &p, &bag, records.len());
                println!("{}", serde_json::to_string_pretty(&doc).unwrap_or_default());
            } else {
                println!(
                    "{}: {} samples at 25 Hz ({:.1} s) against a path of {:.0} m, {:.0} s\n",
                    bag.display(),
                    records.len(),
                    m.duration_s,
                    p.length(),
                    p.duration()
                );
                print!("{}", compare::tables(&summaries, 1));
            }
            ExitCode::SUCCESS
        }
        Command::Reestimate { bag, path, ekf, pose_topic, json } => {
            let topics = metrics::Topics { pose: pose_topic, ..Default::default() };
            let result = reestimate::ekf_settings(ekf.as_deref()).and_then(|params| {
                let p = metrics::load_path(&path)?;
                let b = aros_agent::bag::Bag::open(&bag).map_err(metrics::MetricsError::from)?;
                reestimate::reestimate_bag(&b, &p, &topics, params).map(|r| (p, r))
            });
            let (p, [(records, recorded), (_, again)]) = match result {
                Ok(x) => x,
                Err(e) => return fail(e),
            };
            let summaries = vec![compare::summary_of("recorded", &[recorded]), compare::summary_of("reestimated", &[again])];
            if json {
                let mut doc = bag_document(&summaries, &p, &bag, records.len());
                doc["ekf"] = serde_json::to_value(reestimate::ekf_settings(ekf.as_deref()).unwrap_or_default()).unwrap_or_default();
                println!("{}", serde_json::to_string_pretty(&doc).unwrap_or_default());
            } else {
                println!(
                    "{}: {} samples at 25 Hz, re-estimated with the EKF's settings {}\n",
                    bag.display(),
                    records.len(),
                    ekf.as_deref().unwrap_or("(defaults)")
                );
                print!("{}", compare::tables(&summaries, 1));
            }
            ExitCode::SUCCESS
        }
        Command::Run(args) => {
            let RunArgs {
                config: _,
                server,
                token,
                token_file,
                ca,
                client_cert,
                client_key,
                allow_insecure,
                name,
                robot,
                time_scale,
                spool,
                no_resume,
                ros_domain_id,
                node_name,
                remaps,
                topics,
                cmd_vel_stamped,
                gnss,
                initial_pose,
            } = *args;
            let (token, source) = match credentials::robot_token(token, token_file, |k| std::env::var(k).ok()) {
                Ok(t) => t,
                Err(e) => return fail(e),
            };
            if source == credentials::TokenSource::Argument {
                tracing::warn!(
                    "--token on the command line can be read by every local user (ps); use --token-file, AROS_ROBOT_TOKEN or the systemd credential"
                );
            }
            let security = aros_agent::agent::tls::LinkSecurity { ca, client_cert, client_key, allow_insecure };
            if let Err(e) = aros_agent::agent::tls::cleartext(&server, allow_insecure) {
                return fail(e);
            }
            let args = run::RobotArgs { robot, time_scale, domain: ros_domain_id, node_name, topics_file: topics, remaps, cmd_vel_stamped, gnss, initial_pose };
            if let Err(e) = args.check() {
                return fail(e);
            }
            let rt = match tokio::runtime::Runtime::new() {
                Ok(rt) => rt,
                Err(e) => return fail(format!("cannot start the runtime: {e}")),
            };
            let robot = match args.robot() {
                Ok(r) => r,
                Err(e) => return fail(e),
            };
            if let aros_agent::agent::robot::Robot::Ros2(b) = &robot {
                let t = b.topics();
                eprintln!(
                    "aros-agent {name}: ROS 2 domain {}: publishing {} ({}) and {}; subscribed to {}, {} and {}",
                    args.domain.unwrap_or_else(aros_agent::ros2::domain_from_env),
                    t.cmd_vel,
                    if t.cmd_vel_stamped { "TwistStamped" } else { "Twist" },
                    t.estimate,
                    t.odom,
                    t.imu,
                    args.gnss.as_deref().unwrap_or(&t.fix)
                );
            }
            let cfg = aros_agent::agent::AgentConfig { server, token, name, time_scale, spool_dir: Some(spool), resume: !no_resume, robot, security };
            let shutdown = std::sync::Arc::new(tokio::sync::Notify::new());
            let s2 = shutdown.clone();
            rt.block_on(async move {
                tokio::spawn(async move {
                    // SIGINT or SIGTERM: the onboard loop stops the robot (zero twists for 0.5 s) as the agent exits.
                    let term = async {
                        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                            Ok(mut s) => {
                                s.recv().await;
                            }
                            Err(_) => std::future::pending::<()>().await,
                        }
                    };
                    tokio::select! {
                        _ = tokio::signal::ctrl_c() => {}
                        _ = term => {}
                    }
                    s2.notify_waiters();
                    s2.notify_one();
                });
                match aros_agent::agent::run_agent(cfg, shutdown).await {
                    Ok(()) => ExitCode::SUCCESS,
                    Err(e) => fail(e),
                }
            })
        }
        Command::Trial { controller, seed, params, field } => {
            let kind: ControllerKind = match controller.parse() {
                Ok(k) => k,
                Err(e) => return fail(e),
            };
            let mut overrides = match params.as_deref().map(serde_json::from_str::<serde_json::Value>).transpose() {
                Ok(v) => v.unwrap_or(serde_json::json!({})),
                Err(e) => return fail(format!("--params is not valid JSON: {e}")),
            };
            if let Some(o) = overrides.as_object_mut() {
                o.entry("variant").or_insert_with(|| field.variant.name().into());
            }
            let p = match ControllerParams::from_json(kind, &overrides) {
                Ok(p) => p,
                Err(e) => return fail(e),
            };
            run_field(vec![kind], vec![seed], Some(p), field)
        }
        Command::Compare { seeds, controllers, field } => {
            if !(1..=100).contains(&seeds) {
                return fail(format!("--seeds must be between 1 and 100, got {seeds}"));
            }
            let kinds: Result<Vec<ControllerKind>, _> = match controllers {
                Some(list) => list.split(',').map(|s| s.trim().parse()).collect(),
                None => Ok(ControllerKind::ALL.to_vec()),
            };
            match kinds {
                Ok(k) => run_field(k, (1..=seeds).collect(), None, field),
                Err(e) => fail(e),
            }
        }
        Command::Demo { controller, trajectory, duration, offset_y, offset_theta, json } => {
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
            match demo::run_demo(&kinds, &trajectory, duration, Pose::new(0.0, offset_y, offset_theta)) {
                Err(e) => {
                    eprintln!("aros-agent demo: {e}");
                    ExitCode::from(2)
                }
                Ok(rows) if json => {
                    println!("{}", serde_json::to_string_pretty(&rows).unwrap_or_default());
                    ExitCode::SUCCESS
                }
                Ok(rows) => {
                    println!("closed loop on the nominal model, {trajectory}, {duration} s, start offset y={offset_y} m θ={offset_theta} rad");
                    println!(
                        "{:<8} {:>12} {:>12} {:>7} {:>7} {:>8} {:>11} {:>9}",
                        "ctrl", "final |e_p|", "final |θe|", "max|v|", "max|ω|", "failures", "median µs", "p99 µs"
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
