//! Launch-file layering: embedded defaults, then the user's launch file, then
//! `--set KEY=VALUE` overrides, all on [`toml::Value`].
//!
//! The embedded default is the full schema: every key that exists appears in
//! it. A layer may only change keys the default has, and only with a value of
//! a compatible TOML type (an integer is accepted where a float is expected
//! and converted). A few *open tables* (e.g. `faults`, an array of tables that
//! is empty or absent in the default) are free-form: a layer replaces them
//! wholesale and nothing inside them is checked here; their typed
//! deserialization ([`to_typed`]) checks them instead.

use std::fmt;
use std::path::Path;

use serde::de::DeserializeOwned;
use toml::{Table, Value};

/// Name used as the `source` of errors in the embedded default.
pub const DEFAULT_SOURCE: &str = "built-in defaults";
/// Name used as the `source` of errors in `--set` overrides.
pub const SET_SOURCE: &str = "--set";

/// Why a launch configuration could not be assembled.
///
/// Every variant names the offending key (or the source that failed to
/// parse). `source` is the layer the problem came from: [`DEFAULT_SOURCE`],
/// the user's launch file path, or [`SET_SOURCE`].
#[derive(Debug, Clone, PartialEq)]
pub enum OverlayError {
    /// A layer is not valid TOML. `message` carries the line and column.
    Parse {
        /// The layer that failed to parse.
        source: String,
        /// The parser's message, with line/column information.
        message: String,
    },
    /// A layer names a key the default schema does not have.
    UnknownKey {
        /// Full dotted path of the key, e.g. `waves.gian`.
        key: String,
        /// The layer that named it.
        source: String,
    },
    /// A layer gives a key a value of an incompatible TOML type.
    BadValue {
        /// Full dotted path of the key.
        key: String,
        /// The TOML type the default has (`float`, `integer`, `string`, ...).
        expected: String,
        /// The TOML type that was given.
        got: String,
        /// The layer that gave it.
        source: String,
    },
    /// A `--set` argument is not of the form `KEY=VALUE`.
    BadSet {
        /// The argument as given.
        arg: String,
    },
    /// The merged configuration does not deserialize into the typed config.
    Type {
        /// Dotted path of the offending value (`<root>` for the whole config).
        key: String,
        /// The deserializer's message.
        message: String,
    },
}

impl OverlayError {
    /// Process exit code for a configuration error (usage error): always 2.
    pub fn exit_code(&self) -> i32 {
        2
    }

    /// The dotted key the error is about, if it is about one key.
    pub fn key(&self) -> Option<&str> {
        match self {
            OverlayError::UnknownKey { key, .. }
            | OverlayError::BadValue { key, .. }
            | OverlayError::Type { key, .. } => Some(key),
            OverlayError::Parse { .. } | OverlayError::BadSet { .. } => None,
        }
    }
}

impl fmt::Display for OverlayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            OverlayError::Parse { source, message } => {
                write!(f, "{source}: invalid TOML: {}", message.trim_end())
            }
            OverlayError::UnknownKey { key, source } => {
                write!(f, "{source}: unknown key `{key}`")
            }
            OverlayError::BadValue {
                key,
                expected,
                got,
                source,
            } => write!(f, "{source}: key `{key}` expects a {expected}, got a {got}"),
            OverlayError::BadSet { arg } => write!(
                f,
                "--set `{arg}`: expected KEY=VALUE with KEY a dotted path (e.g. run.scenario=step)"
            ),
            OverlayError::Type { key, message } => {
                write!(f, "launch configuration: key `{key}`: {message}")
            }
        }
    }
}

// Implemented by hand rather than with thiserror: thiserror treats a field
// named `source` as the error's cause, and here it is the layer's name.
impl std::error::Error for OverlayError {}

/// Assemble a launch configuration from its layers.
///
/// * `default_toml` — the embedded default, the full schema.
/// * `user_file` — the user's launch file as `(path, contents)`; the path is
///   only used to name the source in errors.
/// * `sets` — `--set KEY=VALUE` arguments, applied in order. `KEY` is a
///   dotted path that must exist; `VALUE` is parsed as a TOML value, and if
///   it is not valid TOML it is taken as a string (so `run.scenario=step`
///   needs no quotes).
/// * `open_tables` — dotted paths whose contents are free-form (e.g.
///   `"faults"` for `[[faults]]`). They may be absent from the default; a
///   layer replaces them wholesale.
pub fn load_layers(
    default_toml: &str,
    user_file: Option<(&Path, &str)>,
    sets: &[String],
    open_tables: &[&str],
) -> Result<Value, OverlayError> {
    let mut base = parse_table(default_toml, DEFAULT_SOURCE)?;
    if let Some((path, text)) = user_file {
        let source = path.display().to_string();
        let user = parse_table(text, &source)?;
        merge_table(&mut base, user, "", &source, open_tables)?;
    }
    for arg in sets {
        apply_set(&mut base, arg, open_tables)?;
    }
    Ok(Value::Table(base))
}

/// Deserialize a merged configuration into a typed config; a type error
/// names the dotted path of the offending value.
pub fn to_typed<T: DeserializeOwned>(v: Value) -> Result<T, OverlayError> {
    serde_path_to_error::deserialize(v).map_err(|e| {
        let path = e.path().to_string();
        let key = if path.is_empty() || path == "." {
            "<root>".to_string()
        } else {
            path
        };
        OverlayError::Type {
            key,
            message: e.into_inner().message().to_string(),
        }
    })
}

fn parse_table(text: &str, source: &str) -> Result<Table, OverlayError> {
    text.parse::<Table>().map_err(|e| OverlayError::Parse {
        source: source.to_string(),
        message: e.to_string(),
    })
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

fn is_open(path: &str, open_tables: &[&str]) -> bool {
    open_tables
        .iter()
        .any(|o| path == *o || path.strip_prefix(o).is_some_and(|r| r.starts_with('.')))
}

/// Merge `over` into `base`; every key of `over` must exist in `base`
/// (except under open tables).
fn merge_table(
    base: &mut Table,
    over: Table,
    prefix: &str,
    source: &str,
    open_tables: &[&str],
) -> Result<(), OverlayError> {
    for (k, v) in over {
        let path = join(prefix, &k);
        if is_open(&path, open_tables) {
            base.insert(k, v);
            continue;
        }
        match base.get_mut(&k) {
            None => {
                return Err(OverlayError::UnknownKey {
                    key: path,
                    source: source.to_string(),
                })
            }
            Some(slot) => set_checked(slot, v, &path, source, open_tables)?,
        }
    }
    Ok(())
}

/// Replace `slot` with `new`, checking the TOML type against the old value.
fn set_checked(
    slot: &mut Value,
    new: Value,
    path: &str,
    source: &str,
    open_tables: &[&str],
) -> Result<(), OverlayError> {
    match (slot, new) {
        (Value::Table(base), Value::Table(over)) => {
            merge_table(base, over, path, source, open_tables)
        }
        (slot, new) => {
            *slot = coerce(slot, new, path, source)?;
            Ok(())
        }
    }
}

fn bad(path: &str, expected: &Value, got: &Value, source: &str) -> OverlayError {
    OverlayError::BadValue {
        key: path.to_string(),
        expected: expected.type_str().to_string(),
        got: got.type_str().to_string(),
        source: source.to_string(),
    }
}

/// Check `new` against the default's value `old` and convert where allowed
/// (integer → float, elementwise in arrays).
fn coerce(old: &Value, new: Value, path: &str, source: &str) -> Result<Value, OverlayError> {
    match (old, new) {
        (Value::Float(_), Value::Integer(i)) => Ok(Value::Float(i as f64)),
        (Value::Array(old_items), Value::Array(new_items)) => {
            // The default's first element is the element schema; an empty
            // default array accepts anything.
            match old_items.first() {
                None => Ok(Value::Array(new_items)),
                Some(proto) => new_items
                    .into_iter()
                    .enumerate()
                    .map(|(i, item)| match (proto, item) {
                        (Value::Table(p), Value::Table(t)) => {
                            // Arrays of tables in the schema: each entry is
                            // checked against the default's first entry.
                            let mut entry = p.clone();
                            merge_table(&mut entry, t, &format!("{path}[{i}]"), source, &[])?;
                            Ok(Value::Table(entry))
                        }
                        (p, item) => coerce(p, item, &format!("{path}[{i}]"), source),
                    })
                    .collect::<Result<Vec<_>, _>>()
                    .map(Value::Array),
            }
        }
        (old, new) if std::mem::discriminant(old) == std::mem::discriminant(&new) => Ok(new),
        (old, new) => Err(bad(path, old, &new, source)),
    }
}

/// Parse a `--set` value: a TOML value, or else the raw text as a string.
fn parse_set_value(raw: &str) -> Value {
    let doc = format!("v = {raw}");
    match doc.parse::<Table>() {
        Ok(mut t) if t.len() == 1 => t.remove("v").unwrap_or_else(|| Value::String(raw.into())),
        _ => Value::String(raw.to_string()),
    }
}

fn apply_set(base: &mut Table, arg: &str, open_tables: &[&str]) -> Result<(), OverlayError> {
    let bad_set = || OverlayError::BadSet {
        arg: arg.to_string(),
    };
    let (key, raw) = arg.split_once('=').ok_or_else(bad_set)?;
    let key = key.trim();
    let segments: Vec<&str> = key.split('.').map(str::trim).collect();
    if key.is_empty() || segments.iter().any(|s| s.is_empty()) {
        return Err(bad_set());
    }
    let value = parse_set_value(raw.trim());
    let unknown = || OverlayError::UnknownKey {
        key: key.to_string(),
        source: SET_SOURCE.to_string(),
    };

    let mut table = base;
    let mut path = String::new();
    let (last, parents) = segments.split_last().ok_or_else(bad_set)?;
    for seg in parents {
        path = join(&path, seg);
        let open = is_open(&path, open_tables);
        if open && !table.contains_key(*seg) {
            table.insert(seg.to_string(), Value::Table(Table::new()));
        }
        table = match table.get_mut(*seg) {
            Some(Value::Table(t)) => t,
            _ => return Err(unknown()),
        };
    }
    if is_open(key, open_tables) {
        table.insert(last.to_string(), value);
        return Ok(());
    }
    match table.get_mut(*last) {
        None => Err(unknown()),
        Some(slot) => set_checked(slot, value, key, SET_SOURCE, open_tables),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    const DEFAULT: &str = r#"
[run]
scenario = "world-hold"
duration_s = 20.0
seed = 7
record = true

[waves]
gain = 1.0
hs_m = 0.5
axes = [1.0, 1.0, 0.0]

[controller]
kind = "pid"
[controller.pid]
kp = [10.0, 10.0, 5.0]
"#;

    const OPEN: &[&str] = &["faults"];

    fn sets(s: &[&str]) -> Vec<String> {
        s.iter().map(|s| s.to_string()).collect()
    }

    fn get<'a>(v: &'a Value, path: &str) -> &'a Value {
        path.split('.').fold(v, |v, k| &v[k])
    }

    #[test]
    fn default_alone_round_trips() {
        let v = load_layers(DEFAULT, None, &[], OPEN).unwrap();
        assert_eq!(get(&v, "run.scenario").as_str(), Some("world-hold"));
        assert_eq!(get(&v, "controller.pid.kp").as_array().unwrap().len(), 3);
    }

    #[test]
    fn user_file_merges_recursively() {
        let user = "[waves]\ngain = 2\n[controller.pid]\nkp = [1, 2, 3.5]\n";
        let v = load_layers(DEFAULT, Some((Path::new("launch.toml"), user)), &[], OPEN).unwrap();
        // Integer accepted for float and converted.
        assert_eq!(get(&v, "waves.gain"), &Value::Float(2.0));
        // Untouched siblings keep their defaults.
        assert_eq!(get(&v, "waves.hs_m"), &Value::Float(0.5));
        assert_eq!(get(&v, "run.seed"), &Value::Integer(7));
        let kp = get(&v, "controller.pid.kp").as_array().unwrap();
        assert_eq!(kp[1], Value::Float(2.0));
        assert_eq!(kp[2], Value::Float(3.5));
    }

    #[test]
    fn unknown_key_in_user_file_is_named() {
        let user = "[waves]\ngian = 2.0\n";
        let e =
            load_layers(DEFAULT, Some((Path::new("launch.toml"), user)), &[], OPEN).unwrap_err();
        assert_eq!(
            e,
            OverlayError::UnknownKey {
                key: "waves.gian".into(),
                source: "launch.toml".into()
            }
        );
        assert!(e.to_string().contains("waves.gian"));
        assert!(e.to_string().contains("launch.toml"));
        assert_eq!(e.exit_code(), 2);
    }

    #[test]
    fn unknown_nested_table_is_named() {
        let user = "[controller.lqr]\nq = 1.0\n";
        let e = load_layers(DEFAULT, Some((Path::new("l.toml"), user)), &[], OPEN).unwrap_err();
        assert_eq!(e.key(), Some("controller.lqr"));
    }

    #[test]
    fn open_tables_are_free_form() {
        let user = r#"
[[faults]]
kind = "cable-snap"
cable = 2
at_s = 5.0

[[faults]]
kind = "imu-stuck"
"#;
        let v = load_layers(DEFAULT, Some((Path::new("launch.toml"), user)), &[], OPEN).unwrap();
        let faults = v["faults"].as_array().unwrap();
        assert_eq!(faults.len(), 2);
        assert_eq!(faults[0]["cable"], Value::Integer(2));
        // Also when present in the default as an empty array.
        let def = format!("faults = []\n{DEFAULT}");
        let v = load_layers(&def, Some((Path::new("launch.toml"), user)), &[], OPEN).unwrap();
        assert_eq!(v["faults"].as_array().unwrap().len(), 2);
        // But not when the path is not declared open.
        let e = load_layers(DEFAULT, Some((Path::new("launch.toml"), user)), &[], &[]).unwrap_err();
        assert_eq!(e.key(), Some("faults"));
    }

    #[test]
    fn set_parses_toml_values_and_falls_back_to_string() {
        let v = load_layers(
            DEFAULT,
            None,
            &sets(&[
                "run.scenario=step",
                "run.duration_s=5",
                "run.seed = 42",
                "run.record=false",
                "waves.axes=[0, 0.5, 1]",
                "controller.kind=\"smc\"",
            ]),
            OPEN,
        )
        .unwrap();
        assert_eq!(get(&v, "run.scenario").as_str(), Some("step"));
        assert_eq!(get(&v, "run.duration_s"), &Value::Float(5.0));
        assert_eq!(get(&v, "run.seed"), &Value::Integer(42));
        assert_eq!(get(&v, "run.record"), &Value::Boolean(false));
        assert_eq!(get(&v, "waves.axes")[2], Value::Float(1.0));
        assert_eq!(get(&v, "controller.kind").as_str(), Some("smc"));
    }

    #[test]
    fn set_applies_after_user_file() {
        let user = "[waves]\ngain = 3.0\n";
        let v = load_layers(
            DEFAULT,
            Some((Path::new("launch.toml"), user)),
            &sets(&["waves.gain=4.5"]),
            OPEN,
        )
        .unwrap();
        assert_eq!(get(&v, "waves.gain"), &Value::Float(4.5));
    }

    #[test]
    fn set_unknown_key_names_key_and_set() {
        let e = load_layers(DEFAULT, None, &sets(&["waves.gian=2"]), OPEN).unwrap_err();
        assert_eq!(
            e,
            OverlayError::UnknownKey {
                key: "waves.gian".into(),
                source: "--set".into()
            }
        );
        let e = load_layers(DEFAULT, None, &sets(&["run.scenario.x=2"]), OPEN).unwrap_err();
        assert_eq!(e.key(), Some("run.scenario.x"));
        assert!(e.to_string().contains("--set"));
    }

    #[test]
    fn set_type_mismatches() {
        let cases = [
            ("run.seed=1.5", "run.seed", "integer", "float"),
            ("waves.gain=big", "waves.gain", "float", "string"),
            ("run.scenario=3", "run.scenario", "string", "integer"),
            ("run.record=1", "run.record", "boolean", "integer"),
            ("waves=2.0", "waves", "table", "float"),
            ("waves.axes=[1, \"x\"]", "waves.axes[1]", "float", "string"),
        ];
        for (arg, key, expected, got) in cases {
            let e = load_layers(DEFAULT, None, &sets(&[arg]), OPEN).unwrap_err();
            match &e {
                OverlayError::BadValue {
                    key: k,
                    expected: ex,
                    got: g,
                    ..
                } => {
                    assert_eq!(
                        (k.as_str(), ex.as_str(), g.as_str()),
                        (key, expected, got),
                        "{arg}"
                    )
                }
                other => panic!("{arg}: unexpected {other:?}"),
            }
            assert!(e.to_string().contains(key), "{e}");
        }
    }

    #[test]
    fn set_on_open_table() {
        let v = load_layers(DEFAULT, None, &sets(&["faults=[{kind=\"x\"}]"]), OPEN).unwrap();
        assert_eq!(v["faults"][0]["kind"].as_str(), Some("x"));
    }

    #[test]
    fn bad_set_without_equals() {
        for arg in ["run.scenario", "=3", "run..seed=3"] {
            let e = load_layers(DEFAULT, None, &sets(&[arg]), OPEN).unwrap_err();
            assert_eq!(e, OverlayError::BadSet { arg: arg.into() });
            assert_eq!(e.exit_code(), 2);
        }
    }

    #[test]
    fn parse_errors_carry_line_info() {
        let user = "[waves]\ngain = 1.0\nhs_m = = 2\n";
        let e =
            load_layers(DEFAULT, Some((Path::new("launch.toml"), user)), &[], OPEN).unwrap_err();
        match &e {
            OverlayError::Parse { source, message } => {
                assert_eq!(source, "launch.toml");
                assert!(message.contains("line 3"), "{message}");
            }
            other => panic!("unexpected {other:?}"),
        }
        let e = load_layers("x = ", None, &[], OPEN).unwrap_err();
        assert!(matches!(e, OverlayError::Parse { ref source, .. } if source == DEFAULT_SOURCE));
    }

    #[derive(Debug, Deserialize)]
    #[allow(dead_code)]
    struct Cfg {
        run: Run,
        waves: Waves,
    }
    #[derive(Debug, Deserialize)]
    #[allow(dead_code)]
    struct Run {
        scenario: String,
        duration_s: f64,
        seed: u8,
        record: bool,
    }
    #[derive(Debug, Deserialize)]
    #[allow(dead_code)]
    struct Waves {
        gain: f64,
        hs_m: f64,
        axes: [f64; 3],
    }

    #[test]
    fn to_typed_ok_and_errors_name_the_path() {
        let v = load_layers(DEFAULT, None, &sets(&["run.duration_s=3"]), OPEN).unwrap();
        let cfg: Cfg = to_typed(v).unwrap();
        assert_eq!(cfg.run.duration_s, 3.0);
        assert_eq!(cfg.waves.axes, [1.0, 1.0, 0.0]);

        // seed fits the TOML integer type but not u8.
        let v = load_layers(DEFAULT, None, &sets(&["run.seed=300"]), OPEN).unwrap();
        let e = to_typed::<Cfg>(v).unwrap_err();
        assert_eq!(e.key(), Some("run.seed"), "{e}");
        assert!(e.to_string().contains("run.seed"));

        let v = load_layers(DEFAULT, None, &sets(&["waves.axes=[1.0]"]), OPEN).unwrap();
        let e = to_typed::<Cfg>(v).unwrap_err();
        assert!(e.to_string().contains("waves.axes"), "{e}");
    }
}
