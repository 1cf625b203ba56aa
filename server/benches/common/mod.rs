//! What the benchmarks share: starting the server under test.

use std::process::Child;

/// Waits for `child` (an `aros-server` started with its stdout piped) to
/// print its listening line, then drains the rest of its stdout.
pub fn wait_listening(child: &mut Child) {
    let mut out = std::io::BufReader::new(child.stdout.take().expect("the server's stdout is piped"));
    let mut first = String::new();
    std::io::BufRead::read_line(&mut out, &mut first).expect("the server's first line");
    assert!(first.contains("listening on"), "{first}");
    std::thread::spawn(move || std::io::copy(&mut out, &mut std::io::sink()));
}
