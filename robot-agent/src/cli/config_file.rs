//! `aros-agent run --config FILE`: every flag of `run` as a TOML key, the
//! key spelt as the flag without its dashes (`time-scale` or `time_scale`).
//! A flag on the command line, or its environment variable, overrides the
//! file; a key the command does not have is an error that names it.
//!
//! ```toml
//! server = "https://aros.example.org"
//! token-file = "/etc/aros/robot-token"
//! name = "orchard-1"
//! robot = "ros2"
//! remap = ["/odom:=/wheel/odometry"]
//! ```
//!
//! The file becomes arguments placed before the command line's, so clap
//! checks every value as it checks a flag's, and names the flag.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// Why the configuration file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    #[error("--config {0}: cannot read it: {1}")]
    Read(PathBuf, String),
    #[error("--config {0}: not TOML: {1}")]
    Toml(PathBuf, String),
    #[error("--config {file}: unknown key `{key}`; `aros-agent run` takes: {known}")]
    Unknown { file: PathBuf, key: String, known: String },
    #[error("--config {file}: `{key}`: {reason}")]
    Value { file: PathBuf, key: String, reason: String },
    #[error("--config needs a file")]
    NoFile,
}

/// The `run` arguments' `--config` value, if any, and where it sits.
fn config_arg(args: &[OsString], from: usize) -> Result<Option<(usize, usize, PathBuf)>, ConfigFileError> {
    for (i, a) in args.iter().enumerate().skip(from) {
        let Some(a) = a.to_str() else { continue };
        if a == "--" {
            break;
        }
        if a == "--config" {
            let file = args.get(i + 1).ok_or(ConfigFileError::NoFile)?;
            return Ok(Some((i, 2, PathBuf::from(file))));
        }
        if let Some(f) = a.strip_prefix("--config=") {
            return Ok(Some((i, 1, PathBuf::from(f))));
        }
    }
    Ok(None)
}

/// Whether the command line (after `run`) gives `arg` itself.
fn given(args: &[OsString], arg: &clap::Arg) -> bool {
    let longs: Vec<String> = arg.get_long_and_visible_aliases().unwrap_or_default().into_iter().map(|l| format!("--{l}")).collect();
    let short = arg.get_short().map(|c| format!("-{c}"));
    args.iter().filter_map(|a| a.to_str()).any(|a| {
        longs.iter().any(|l| a == l || a.strip_prefix(l.as_str()).is_some_and(|r| r.starts_with('='))) || short.as_deref().is_some_and(|s| a.starts_with(s))
    })
}

/// One TOML value as the flag's arguments.
fn as_args(file: &Path, key: &str, long: &str, takes_value: bool, value: &toml::Value) -> Result<Vec<OsString>, ConfigFileError> {
    let bad = |reason: &str| ConfigFileError::Value { file: file.to_path_buf(), key: key.to_string(), reason: reason.to_string() };
    let scalar = |v: &toml::Value| -> Result<String, ConfigFileError> {
        match v {
            toml::Value::String(s) => Ok(s.clone()),
            toml::Value::Integer(i) => Ok(i.to_string()),
            toml::Value::Float(f) => Ok(f.to_string()),
            toml::Value::Boolean(_) => Err(bad("expected a value, not true or false")),
            _ => Err(bad("expected a string or a number")),
        }
    };
    if !takes_value {
        return match value {
            toml::Value::Boolean(true) => Ok(vec![format!("--{long}").into()]),
            toml::Value::Boolean(false) => Ok(vec![]),
            _ => Err(bad("a switch: expected true or false")),
        };
    }
    let values = match value {
        toml::Value::Array(items) => items.iter().map(scalar).collect::<Result<Vec<_>, _>>()?,
        v => vec![scalar(v)?],
    };
    Ok(values.into_iter().map(|v| OsString::from(format!("--{long}={v}"))).collect())
}

/// `args` (the whole command line, program name first) with the `run`
/// sub-command's `--config FILE` replaced by the file's keys, placed
/// before the command line's own flags. `env` says whether an environment
/// variable is set.
pub fn expand(args: Vec<OsString>, command: &clap::Command, env: impl Fn(&str) -> bool) -> Result<Vec<OsString>, ConfigFileError> {
    let Some(run_at) = args.iter().position(|a| a == "run") else { return Ok(args) };
    let Some(run) = command.find_subcommand("run") else { return Ok(args) };
    let Some((at, len, file)) = config_arg(&args, run_at + 1)? else { return Ok(args) };
    let text = std::fs::read_to_string(&file).map_err(|e| ConfigFileError::Read(file.clone(), e.to_string()))?;
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| ConfigFileError::Toml(file.clone(), e.message().to_string()))?;
    let mut rest: Vec<OsString> = args[run_at + 1..].to_vec();
    rest.drain(at - run_at - 1..at - run_at - 1 + len);
    let mut from_file = Vec::new();
    for (key, value) in &table {
        let spelt = key.replace('_', "-");
        let arg = run
            .get_arguments()
            .find(|a| a.get_id() != "config" && a.get_long_and_visible_aliases().unwrap_or_default().contains(&spelt.as_str()))
            .ok_or_else(|| ConfigFileError::Unknown {
                file: file.clone(),
                key: key.clone(),
                known: run.get_arguments().filter_map(|a| a.get_long()).filter(|l| *l != "config" && *l != "help").collect::<Vec<_>>().join(", "),
            })?;
        let env_set = arg.get_env().and_then(|e| e.to_str()).is_some_and(&env);
        if given(&rest, arg) || env_set {
            continue;
        }
        let long = arg.get_long().unwrap_or(&spelt);
        from_file.extend(as_args(&file, key, long, arg.get_action().takes_values(), value)?);
    }
    let mut out: Vec<OsString> = args[..=run_at].to_vec();
    out.extend(from_file);
    out.extend(rest);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::{Arg, ArgAction, Command};

    fn command() -> Command {
        Command::new("aros-agent").subcommand(
            Command::new("run")
                .arg(Arg::new("server").long("server"))
                .arg(Arg::new("name").long("name"))
                .arg(Arg::new("time_scale").long("time-scale"))
                .arg(Arg::new("remaps").long("remap").short('r').action(ArgAction::Append))
                .arg(Arg::new("no_resume").long("no-resume").action(ArgAction::SetTrue))
                .arg(Arg::new("token_file").long("token-file").env("AROS_ROBOT_TOKEN_FILE"))
                .arg(Arg::new("config").long("config")),
        )
    }

    fn args(s: &str) -> Vec<OsString> {
        s.split_whitespace().map(OsString::from).collect()
    }

    fn expanded(toml: &str, line: &str, env: &[&str]) -> Result<Vec<String>, ConfigFileError> {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("agent.toml");
        std::fs::write(&f, toml).unwrap();
        let line = line.replace("FILE", &f.display().to_string());
        let out = expand(args(&line), &command(), |k| env.contains(&k))?;
        Ok(out.into_iter().map(|a| a.into_string().unwrap()).collect())
    }

    #[test]
    fn keys_become_flags_and_the_command_line_wins() {
        let toml = "server = \"https://a\"\nname = \"r1\"\ntime_scale = 2.5\nremap = [\"/a:=/b\", \"/c:=/d\"]\nno-resume = true\ntoken-file = \"/t\"\n";
        let out = expanded(toml, "aros-agent run --config FILE --name r2", &[]).unwrap();
        assert_eq!(
            out,
            [
                "aros-agent",
                "run",
                "--no-resume",
                "--remap=/a:=/b",
                "--remap=/c:=/d",
                "--server=https://a",
                "--time-scale=2.5",
                "--token-file=/t",
                "--name",
                "r2"
            ]
        );
        let out = expanded(toml, "aros-agent run -r /x:=/y --config=FILE", &["AROS_ROBOT_TOKEN_FILE"]).unwrap();
        assert!(!out.iter().any(|a| a.starts_with("--remap") || a.starts_with("--token-file")), "{out:?}");
        assert!(out.contains(&"--name=r1".to_string()));
        assert_eq!(expanded("", "aros-agent run --name x", &[]).unwrap(), ["aros-agent", "run", "--name", "x"]);
    }

    #[test]
    fn an_unknown_key_or_a_wrong_value_is_named() {
        let e = expanded("sever = \"x\"\n", "aros-agent run --config FILE", &[]).unwrap_err().to_string();
        assert!(e.contains("unknown key `sever`") && e.contains("server"), "{e}");
        let e = expanded("no-resume = \"yes\"\n", "aros-agent run --config FILE", &[]).unwrap_err().to_string();
        assert!(e.contains("`no-resume`") && e.contains("true or false"), "{e}");
        let e = expanded("name = [1, {a = 2}]\n", "aros-agent run --config FILE", &[]).unwrap_err().to_string();
        assert!(e.contains("`name`"), "{e}");
        let e = expanded("name = \n", "aros-agent run --config FILE", &[]).unwrap_err().to_string();
        assert!(e.contains("not TOML"), "{e}");
        assert!(matches!(expand(args("aros-agent run --config"), &command(), |_| false), Err(ConfigFileError::NoFile)));
    }
}
