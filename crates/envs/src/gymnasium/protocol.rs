//! The child process and its line protocol: spawning, one request and one
//! reply per line with a timeout on every read, and the parsing of replies.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use serde_json::{Map, Value};

use crate::EnvError;

/// The Python side, shipped inside the crate and run with `python -c`.
pub(crate) const SCRIPT: &str = include_str!("bridge.py");

/// The protocol version the script speaks.
pub(crate) const PROTOCOL: u64 = 1;

/// Lines of the child's stderr kept for error messages.
const STDERR_LINES: usize = 30;

/// Longest reply quoted in an error.
const QUOTE_CHARS: usize = 200;

/// A running child: its stdin, a channel of its stdout lines (filled by a
/// reader thread, so every read can time out), and the tail of its stderr.
#[derive(Debug)]
pub(crate) struct Connection {
    /// The environment id, for error messages.
    pub id: String,
    /// The interpreter, for error messages.
    pub interpreter: String,
    child: Child,
    stdin: ChildStdin,
    replies: Receiver<String>,
    stderr: Arc<Mutex<VecDeque<String>>>,
    timeout: Duration,
    /// Set once the child is unusable: every later request returns it.
    failed: Option<EnvError>,
    /// `shutdown` ran.
    closed: bool,
}

/// What a request is, for error messages (`"make"`, `"step 12"`, ...).
pub(crate) type During<'a> = &'a str;

impl Connection {
    /// Start `interpreter -c SCRIPT` with `python_path` prepended to
    /// `PYTHONPATH`, and read its greeting.
    pub fn spawn(
        id: &str,
        interpreter: &str,
        python_path: &[PathBuf],
        timeout: Duration,
    ) -> Result<(Self, Map<String, Value>), EnvError> {
        let mut command = Command::new(interpreter);
        command
            .arg("-c")
            .arg(SCRIPT)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if !python_path.is_empty() {
            let mut paths: Vec<PathBuf> = python_path.to_vec();
            if let Some(existing) = std::env::var_os("PYTHONPATH") {
                paths.extend(std::env::split_paths(&existing));
            }
            if let Ok(joined) = std::env::join_paths(paths) {
                command.env("PYTHONPATH", joined);
            }
        }
        let mut child = command.spawn().map_err(|e| EnvError::PythonNotFound {
            interpreter: interpreter.to_string(),
            reason: e.to_string(),
        })?;
        let (Some(stdin), Some(stdout), Some(stderr)) = (child.stdin.take(), child.stdout.take(), child.stderr.take())
        else {
            let _ = child.kill();
            let _ = child.wait();
            return Err(EnvError::PythonNotFound {
                interpreter: interpreter.to_string(),
                reason: "its standard streams could not be connected".to_string(),
            });
        };
        let (tx, replies) = mpsc::channel();
        thread::spawn(move || {
            let mut reader = BufReader::new(stdout);
            loop {
                let mut line = String::new();
                match reader.read_line(&mut line) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {
                        if tx.send(line).is_err() {
                            break;
                        }
                    }
                }
            }
        });
        let tail = Arc::new(Mutex::new(VecDeque::new()));
        let sink = Arc::clone(&tail);
        thread::spawn(move || {
            let reader = BufReader::new(stderr);
            for line in reader.lines() {
                let Ok(line) = line else { break };
                if let Ok(mut tail) = sink.lock() {
                    if tail.len() == STDERR_LINES {
                        tail.pop_front();
                    }
                    tail.push_back(line);
                }
            }
        });
        let mut this = Self {
            id: id.to_string(),
            interpreter: interpreter.to_string(),
            child,
            stdin,
            replies,
            stderr: tail,
            timeout,
            failed: None,
            closed: false,
        };
        let hello = this.receive("start", 0)?;
        let hello = match this.check(hello, "start") {
            Ok(hello) => hello,
            Err(e) => return Err(this.fail(e)),
        };
        if hello.get("hello").and_then(Value::as_str) != Some("pilco-gymnasium-bridge")
            || hello.get("protocol").and_then(Value::as_u64) != Some(PROTOCOL)
        {
            let reply = Value::Object(hello).to_string();
            return Err(this.fail(this.malformed("start", "not the bridge's greeting (protocol 1)", &reply)));
        }
        Ok((this, hello))
    }

    /// Send one request and wait for its reply (an object with `ok: true`).
    /// `last_step` is the number of steps of the current episode, for the
    /// error if the child dies.
    pub fn request(
        &mut self,
        request: &Value,
        during: During<'_>,
        last_step: usize,
    ) -> Result<Map<String, Value>, EnvError> {
        if let Some(e) = &self.failed {
            return Err(e.clone());
        }
        let mut line = request.to_string();
        line.push('\n');
        let written = self.stdin.write_all(line.as_bytes()).and_then(|()| self.stdin.flush());
        if written.is_err() {
            let e = self.exited(during, last_step);
            return Err(self.fail(e));
        }
        let reply = self.receive(during, last_step)?;
        self.check(reply, during)
    }

    /// Wait for the next line and parse it as a JSON object.
    fn receive(&mut self, during: During<'_>, last_step: usize) -> Result<Map<String, Value>, EnvError> {
        match self.replies.recv_timeout(self.timeout) {
            Ok(line) => match parse_reply(&line) {
                Ok(map) => Ok(map),
                Err(reason) => {
                    let e = self.malformed(during, &reason, &line);
                    Err(self.fail(e))
                }
            },
            Err(RecvTimeoutError::Timeout) => {
                let _ = self.child.kill();
                let _ = self.child.wait();
                let e = EnvError::BridgeTimeout {
                    id: self.id.clone(),
                    during: during.to_string(),
                    seconds: self.timeout.as_secs_f64(),
                };
                Err(self.fail(e))
            }
            Err(RecvTimeoutError::Disconnected) => {
                let e = self.exited(during, last_step);
                Err(self.fail(e))
            }
        }
    }

    /// Map an `ok: false` reply to its error.
    fn check(&self, reply: Map<String, Value>, during: During<'_>) -> Result<Map<String, Value>, EnvError> {
        match reply.get("ok").and_then(Value::as_bool) {
            Some(true) => Ok(reply),
            Some(false) => Err(self.failure(&reply, during)),
            None => Err(self.malformed(during, "no boolean `ok`", &Value::Object(reply).to_string())),
        }
    }

    fn failure(&self, reply: &Map<String, Value>, during: During<'_>) -> EnvError {
        let text = |key: &str| reply.get(key).and_then(Value::as_str).unwrap_or("").to_string();
        let message = text("message");
        match reply.get("error").and_then(Value::as_str) {
            Some("missing_module") => EnvError::PythonModuleMissing {
                interpreter: self.interpreter.clone(),
                module: text("module"),
                install: text("install"),
                message,
            },
            Some("unknown_env") => EnvError::UnknownGymnasiumEnv {
                id: self.id.clone(),
                message,
            },
            Some("unsupported") => EnvError::UnsupportedGymnasiumEnv {
                id: self.id.clone(),
                reason: message,
            },
            _ => EnvError::GymnasiumFailed {
                id: self.id.clone(),
                during: during.to_string(),
                message,
            },
        }
    }

    /// The error for a reply that is not what the protocol says.
    pub fn malformed(&self, during: During<'_>, reason: &str, reply: &str) -> EnvError {
        EnvError::BridgeMalformedReply {
            id: self.id.clone(),
            during: during.to_string(),
            reason: reason.to_string(),
            reply: reply.trim_end().chars().take(QUOTE_CHARS).collect(),
        }
    }

    /// Record `e` as the child's final state (it is unusable from now on).
    pub fn fail(&mut self, e: EnvError) -> EnvError {
        if !matches!(e, EnvError::BridgeTimeout { .. } | EnvError::BridgeChildExited { .. }) {
            // A malformed reply leaves the protocol out of step: stop the child.
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        self.failed = Some(e.clone());
        e
    }

    /// The error for a child that closed its output: its exit status (after
    /// a short grace) and the end of its stderr.
    fn exited(&mut self, during: During<'_>, last_step: usize) -> EnvError {
        let deadline = Instant::now() + Duration::from_secs(2);
        let status = loop {
            match self.child.try_wait() {
                Ok(Some(status)) => break status.to_string(),
                Ok(None) if Instant::now() < deadline => thread::sleep(Duration::from_millis(10)),
                Ok(None) => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    break "closed its output and was stopped".to_string();
                }
                Err(e) => break format!("unknown ({e})"),
            }
        };
        // Let the stderr reader drain what the child wrote last.
        thread::sleep(Duration::from_millis(50));
        let stderr = match self.stderr.lock() {
            Ok(tail) => tail.iter().cloned().collect::<Vec<_>>().join("\n"),
            Err(_) => String::new(),
        };
        EnvError::BridgeChildExited {
            id: self.id.clone(),
            during: during.to_string(),
            last_step,
            status,
            stderr: if stderr.is_empty() {
                "(nothing)".to_string()
            } else {
                stderr
            },
        }
    }

    /// Ask the child to close its environment and exit; stop it if it does
    /// not within a second.
    pub fn shutdown(&mut self) -> Result<(), EnvError> {
        if self.closed {
            return Ok(());
        }
        self.closed = true;
        let result = if self.failed.is_none() {
            let saved = self.timeout;
            self.timeout = saved.min(Duration::from_secs(2));
            let r = self.request(&serde_json::json!({"cmd": "close"}), "close", 0);
            self.timeout = saved;
            r.map(|_| ())
        } else {
            Ok(())
        };
        let deadline = Instant::now() + Duration::from_secs(1);
        loop {
            match self.child.try_wait() {
                Ok(Some(_)) => break,
                Ok(None) if Instant::now() < deadline => thread::sleep(Duration::from_millis(5)),
                _ => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    break;
                }
            }
        }
        if self.failed.is_none() {
            self.failed = Some(EnvError::GymnasiumFailed {
                id: self.id.clone(),
                during: "a request after close".to_string(),
                message: "the bridge was closed".to_string(),
            });
        }
        result
    }
}

impl Drop for Connection {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// Parse one reply line as a JSON object.
pub(crate) fn parse_reply(line: &str) -> Result<Map<String, Value>, String> {
    match serde_json::from_str::<Value>(line) {
        Ok(Value::Object(map)) => Ok(map),
        Ok(_) => Err("not a JSON object".to_string()),
        Err(e) => Err(format!("not JSON ({e})")),
    }
}

/// One number of the protocol: a JSON number, or `"NaN"`, `"Infinity"`,
/// `"-Infinity"`.
pub(crate) fn number(value: &Value) -> Option<f64> {
    match value {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => match s.as_str() {
            "NaN" => Some(f64::NAN),
            "Infinity" => Some(f64::INFINITY),
            "-Infinity" => Some(f64::NEG_INFINITY),
            _ => None,
        },
        _ => None,
    }
}

/// `reply[key]` as a list of numbers, of length `len` if given.
pub(crate) fn numbers(reply: &Map<String, Value>, key: &str, len: Option<usize>) -> Result<Vec<f64>, String> {
    let list = reply
        .get(key)
        .and_then(Value::as_array)
        .ok_or_else(|| format!("`{key}` is not a list"))?;
    let values: Option<Vec<f64>> = list.iter().map(number).collect();
    let values = values.ok_or_else(|| format!("`{key}` has an entry that is not a number"))?;
    match len {
        Some(n) if values.len() != n => Err(format!("`{key}` has {} numbers, expected {n}", values.len())),
        _ => Ok(values),
    }
}

/// `reply[key]` as a boolean.
pub(crate) fn flag(reply: &Map<String, Value>, key: &str) -> Result<bool, String> {
    reply
        .get(key)
        .and_then(Value::as_bool)
        .ok_or_else(|| format!("`{key}` is not a boolean"))
}

/// `reply[key]` as one number.
pub(crate) fn scalar(reply: &Map<String, Value>, key: &str) -> Result<f64, String> {
    reply
        .get(key)
        .and_then(number)
        .ok_or_else(|| format!("`{key}` is not a number"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replies_parse_or_say_why_not() {
        assert!(parse_reply("{\"ok\": true}\n").is_ok());
        assert!(parse_reply("[1, 2]").unwrap_err().contains("object"));
        assert!(parse_reply("hello world").unwrap_err().contains("not JSON"));
        let map = parse_reply(r#"{"obs": [1.5, "NaN", "-Infinity", 2], "r": "Infinity", "t": true}"#).unwrap();
        let obs = numbers(&map, "obs", Some(4)).unwrap();
        assert_eq!(obs[0], 1.5);
        assert!(obs[1].is_nan());
        assert_eq!(obs[2], f64::NEG_INFINITY);
        assert_eq!(obs[3], 2.0);
        assert_eq!(scalar(&map, "r").unwrap(), f64::INFINITY);
        assert!(flag(&map, "t").unwrap());
        assert!(numbers(&map, "obs", Some(3)).unwrap_err().contains("expected 3"));
        assert!(numbers(&map, "r", None).is_err());
        assert!(flag(&map, "obs").is_err());
    }

    #[test]
    fn floats_round_trip_exactly_through_json() {
        // serde_json writes the shortest round-trip form (as Python's repr
        // does) and, with `float_roundtrip`, parses it back exactly.
        for x in [0.1, -1.2000000476837158, 1e-300, 5e-324, 0.07, f64::MAX, 1.0 / 3.0] {
            let text = Value::from(x).to_string();
            let back: Value = serde_json::from_str(&text).unwrap();
            assert_eq!(number(&back).unwrap().to_bits(), x.to_bits(), "{text}");
        }
    }

    #[test]
    fn the_script_is_shipped() {
        assert!(SCRIPT.contains("pilco-gymnasium-bridge"));
        assert!(SCRIPT.contains(&format!("PROTOCOL = {PROTOCOL}")));
    }
}
