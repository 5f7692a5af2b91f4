//! The recording's log channel, `/log`: Foxglove's `foxglove.Log` schema
//! (JSON), which Foxglove's and Lichtblick's Log panel show as they are.

/// The topic of the log channel.
pub const LOG_TOPIC: &str = "/log";
/// Its schema's name.
pub const LOG_SCHEMA_NAME: &str = "foxglove.Log";
/// Its schema (`jsonschema`), the fields of `foxglove.Log`.
pub const LOG_SCHEMA: &str = r#"{
  "title": "foxglove.Log",
  "description": "A log message",
  "type": "object",
  "properties": {
    "timestamp": {
      "type": "object",
      "title": "time",
      "properties": {
        "sec": { "type": "integer", "minimum": 0 },
        "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 }
      }
    },
    "level": {
      "title": "foxglove.LogLevel",
      "type": "integer",
      "oneOf": [
        { "title": "UNKNOWN", "const": 0 },
        { "title": "DEBUG", "const": 1 },
        { "title": "INFO", "const": 2 },
        { "title": "WARNING", "const": 3 },
        { "title": "ERROR", "const": 4 },
        { "title": "FATAL", "const": 5 }
      ]
    },
    "message": { "type": "string" },
    "name": { "type": "string" },
    "file": { "type": "string" },
    "line": { "type": "integer", "minimum": 0 }
  }
}"#;

/// `foxglove.LogLevel`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[repr(u8)]
pub enum LogLevel {
    Unknown = 0,
    Debug = 1,
    Info = 2,
    Warning = 3,
    Error = 4,
    Fatal = 5,
}

impl LogLevel {
    /// The level of `code`.
    pub fn from_code(code: u64) -> LogLevel {
        match code {
            1 => LogLevel::Debug,
            2 => LogLevel::Info,
            3 => LogLevel::Warning,
            4 => LogLevel::Error,
            5 => LogLevel::Fatal,
            _ => LogLevel::Unknown,
        }
    }

    /// The level of a `tracing` line (`ERROR`, `WARN`, `INFO`, `DEBUG`
    /// as its level word), Unknown if it has none.
    pub fn of_line(line: &str) -> LogLevel {
        let words: Vec<&str> = line.split_whitespace().take(3).collect();
        let has = |w: &str| words.contains(&w);
        if has("ERROR") || line.contains("error:") {
            LogLevel::Error
        } else if has("WARN") {
            LogLevel::Warning
        } else if has("INFO") {
            LogLevel::Info
        } else if has("DEBUG") || has("TRACE") {
            LogLevel::Debug
        } else {
            LogLevel::Unknown
        }
    }
}

/// One message of the log channel, as read back.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LogLine {
    /// ns since the Unix epoch.
    pub log_ns: u64,
    pub level: LogLevel,
    /// The process it concerns.
    pub name: String,
    pub message: String,
}

/// `s` without its ANSI colour sequences.
pub fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut it = s.chars().peekable();
    while let Some(c) = it.next() {
        if c == '\x1b' {
            if it.peek() == Some(&'[') {
                it.next();
                for d in it.by_ref() {
                    if d.is_ascii_alphabetic() {
                        break;
                    }
                }
            }
            continue;
        }
        out.push(c);
    }
    out
}

/// A line of a process's log (`tracing`'s format: an RFC 3339 time, the
/// level, the rest) as (time in ns since the Unix epoch, if it has one,
/// level, message).
pub fn parse_line(line: &str) -> (Option<u64>, LogLevel, String) {
    let line = strip_ansi(line);
    let level = LogLevel::of_line(&line);
    let first = line.split_whitespace().next().unwrap_or("");
    let t = humantime::parse_rfc3339_weak(first)
        .ok()
        .and_then(|st| st.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| d.as_nanos() as u64);
    let rest = match t {
        Some(_) => line[line.find(first).map_or(0, |i| i + first.len())..].trim(),
        None => line.trim(),
    };
    // the level word is the field `level` already
    let msg = match rest.split_once(char::is_whitespace) {
        Some(("ERROR" | "WARN" | "INFO" | "DEBUG" | "TRACE", m)) => m.trim(),
        _ => rest,
    };
    (t, level, msg.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tracing_line_gives_its_time_level_and_message() {
        let (t, l, m) =
            parse_line("\x1b[2m2026-12-17T04:10:11.250000Z\x1b[0m \x1b[33m WARN\x1b[0m stillwater_sensor: stale");
        assert_eq!(l, LogLevel::Warning);
        assert_eq!(t, Some(1_797_480_611_250_000_000));
        assert_eq!(m, "stillwater_sensor: stale");
        let (t, l, _) = parse_line("stillwater-sensor: error: boom");
        assert_eq!((t, l), (None, LogLevel::Error));
    }
}
