//! Where `aros-agent run` finds its robot token, first match wins:
//!
//! 1. `--token TOKEN` on the command line (works, with a warning: every
//!    local user can read it in `ps`);
//! 2. `--token-file FILE` (or `AROS_ROBOT_TOKEN_FILE`);
//! 3. the environment variable `AROS_ROBOT_TOKEN`;
//! 4. the systemd credential `$CREDENTIALS_DIRECTORY/aros-robot-token`
//!    (`LoadCredential=aros-robot-token:/etc/aros/robot-token` in the unit).
//!
//! A file's content is the token, surrounding whitespace (a final newline)
//! trimmed; an empty file is an error naming it.

use std::path::{Path, PathBuf};

/// The systemd credential's name.
pub const CREDENTIAL: &str = "aros-robot-token";

/// Where the token came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TokenSource {
    /// `--token` (readable by other local users).
    Argument,
    File(PathBuf),
    Environment,
    Credential(PathBuf),
}

/// Why there is no token.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum TokenError {
    #[error(
        "no robot token: give --token-file FILE, set AROS_ROBOT_TOKEN, or load the systemd credential `{CREDENTIAL}` (POST /api/v1/robots gives the token)"
    )]
    Missing,
    #[error("{0}: cannot read the robot token: {1}")]
    Read(PathBuf, String),
    #[error("{0}: the robot token file is empty")]
    Empty(PathBuf),
}

fn from_file(file: &Path) -> Result<String, TokenError> {
    let text = std::fs::read_to_string(file).map_err(|e| TokenError::Read(file.to_path_buf(), e.to_string()))?;
    let token = text.trim();
    if token.is_empty() {
        return Err(TokenError::Empty(file.to_path_buf()));
    }
    Ok(token.to_string())
}

/// The token, from the flags and `env` (the process environment, or a
/// test's), and where it came from.
pub fn robot_token(argument: Option<String>, file: Option<PathBuf>, env: impl Fn(&str) -> Option<String>) -> Result<(String, TokenSource), TokenError> {
    if let Some(t) = argument.filter(|t| !t.trim().is_empty()) {
        return Ok((t.trim().to_string(), TokenSource::Argument));
    }
    if let Some(f) = file.or_else(|| env("AROS_ROBOT_TOKEN_FILE").map(PathBuf::from)) {
        return Ok((from_file(&f)?, TokenSource::File(f)));
    }
    if let Some(t) = env("AROS_ROBOT_TOKEN").filter(|t| !t.trim().is_empty()) {
        return Ok((t.trim().to_string(), TokenSource::Environment));
    }
    if let Some(dir) = env("CREDENTIALS_DIRECTORY") {
        let f = Path::new(&dir).join(CREDENTIAL);
        if f.exists() {
            return Ok((from_file(&f)?, TokenSource::Credential(f)));
        }
    }
    Err(TokenError::Missing)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn the_first_source_given_wins_and_files_are_trimmed() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("token");
        std::fs::write(&file, "from-file\n").unwrap();
        std::fs::write(dir.path().join(CREDENTIAL), " from-credential \n").unwrap();
        let cred_dir = dir.path().display().to_string();
        let env = |vars: &[(&str, &str)]| {
            let m: HashMap<String, String> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
            move |k: &str| m.get(k).cloned()
        };
        let all = [("AROS_ROBOT_TOKEN", "from-env"), ("CREDENTIALS_DIRECTORY", cred_dir.as_str())];
        assert_eq!(robot_token(Some("arg".into()), Some(file.clone()), env(&all)).unwrap(), ("arg".into(), TokenSource::Argument));
        assert_eq!(robot_token(None, Some(file.clone()), env(&all)).unwrap(), ("from-file".into(), TokenSource::File(file.clone())));
        assert_eq!(robot_token(None, None, env(&all)).unwrap(), ("from-env".into(), TokenSource::Environment));
        let cred = robot_token(None, None, env(&all[1..])).unwrap();
        assert_eq!(cred, ("from-credential".into(), TokenSource::Credential(dir.path().join(CREDENTIAL))));
        assert_eq!(robot_token(None, None, env(&[])).unwrap_err(), TokenError::Missing);
        let empty = dir.path().join("empty");
        std::fs::write(&empty, "\n").unwrap();
        assert!(robot_token(None, Some(empty), env(&[])).unwrap_err().to_string().contains("empty"));
        let e = robot_token(None, Some(dir.path().join("nope")), env(&[])).unwrap_err().to_string();
        assert!(e.contains("nope") && e.contains("cannot read"), "{e}");
    }
}
