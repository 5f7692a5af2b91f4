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
