//! iceoryx2 prefixes of runs and `/dev/shm` hygiene: every run gets a
//! fresh prefix naming its supervisor's pid, and what runs of dead
//! supervisors left behind is removed.

use std::collections::BTreeMap;
use std::path::Path;

use runtime::ipc::{remove_run_leftovers, IpcError};

/// Every prefix of this supervisor starts with this.
pub const PREFIX_STEM: &str = "sw";

/// A fresh iceoryx2 prefix for a run of this process: `sw<pid>_<hex>_`,
/// short (iceoryx2 limits the lengths of the names it builds from it).
pub fn new_prefix() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    let mix = (nanos ^ (nanos >> 29)) as u32;
    format!("{PREFIX_STEM}{}_{mix:x}_", std::process::id())
}

/// The prefix and the supervisor pid of a file name that starts with a
/// prefix of [`new_prefix`]'s form, e.g. `sw123_ab12_xyz.global_mgmt` →
/// (`sw123_ab12_`, 123).
pub fn parse_prefix(file_name: &str) -> Option<(String, u32)> {
    let rest = file_name.strip_prefix(PREFIX_STEM)?;
    let (pid, rest) = rest.split_once('_')?;
    let (hex, _) = rest.split_once('_')?;
    if pid.is_empty()
        || !pid.bytes().all(|b| b.is_ascii_digit())
        || hex.is_empty()
        || !hex.bytes().all(|b| b.is_ascii_hexdigit())
    {
        return None;
    }
    let pid: u32 = pid.parse().ok()?;
    Some((format!("{PREFIX_STEM}{pid}_{hex}_"), pid))
}

/// Names in `/dev/shm` that start with `prefix`.
pub fn shm_files_with_prefix(prefix: &str) -> Vec<String> {
    let Ok(rd) = std::fs::read_dir("/dev/shm") else {
        return Vec::new();
    };
    let mut v: Vec<String> = rd
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect();
    v.sort();
    v
}

/// Best-effort removal of what runs of dead supervisors left behind: every
/// `sw<pid>_<hex>_` prefix in `/dev/shm` whose supervisor pid does not
/// exist any more (its children died with it) is cleaned with
/// [`remove_run_leftovers`], which itself refuses a prefix with a live
/// node. Prefixes of live supervisors (a concurrent test) are never
/// touched. Returns the prefixes cleaned.
pub fn cleanup_orphaned_prefixes(own: &str) -> Vec<String> {
    let Ok(rd) = std::fs::read_dir("/dev/shm") else {
        return Vec::new();
    };
    let mut prefixes: BTreeMap<String, u32> = BTreeMap::new();
    for e in rd.flatten() {
        if let Some((p, pid)) = parse_prefix(&e.file_name().to_string_lossy()) {
            prefixes.insert(p, pid);
        }
    }
    let mut cleaned = Vec::new();
    for (p, pid) in prefixes {
        if p == own || Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        // iceoryx2's cleanup may panic on a torn resource (cf. #1880):
        // never let a stranger's leftovers take this run down.
        let r = std::panic::catch_unwind(|| remove_run_leftovers(&p));
        match r {
            Ok(Ok(_)) => cleaned.push(p),
            Ok(Err(IpcError::PrefixInUse { .. })) => {}
            Ok(Err(e)) => tracing::debug!("cleanup of {p} failed: {e}"),
            Err(_) => tracing::debug!("cleanup of {p} panicked"),
        }
    }
    cleaned
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_are_short_unique_and_parse_back() {
        let a = new_prefix();
        std::thread::sleep(std::time::Duration::from_millis(1));
        let b = new_prefix();
        assert_ne!(a, b);
        assert!(a.len() <= 24, "{a}");
        let (p, pid) = parse_prefix(&format!("{a}iox2_abc.global_mgmt")).expect("parses");
        assert_eq!(p, a);
        assert_eq!(pid, std::process::id());
        assert_eq!(parse_prefix("sw_notours"), None);
        assert_eq!(parse_prefix("swx12_ab_"), None);
        assert_eq!(parse_prefix("sw12_zz_"), None);
        assert_eq!(parse_prefix("iox2_12_ab_"), None);
    }

    #[test]
    fn a_live_supervisors_prefix_is_never_cleaned() {
        // Our own pid is alive: a prefix naming it is skipped even if it is
        // not `own`.
        let mine = format!("{PREFIX_STEM}{}_beef_", std::process::id());
        let fake = format!("/dev/shm/{mine}test.global_mgmt");
        // A test that cannot create its file proves nothing: fail.
        std::fs::write(&fake, b"x").unwrap_or_else(|e| panic!("cannot create {fake}: {e}"));
        let cleaned = cleanup_orphaned_prefixes("other_");
        let kept = Path::new(&fake).exists();
        let _ = std::fs::remove_file(&fake);
        assert!(!cleaned.contains(&mine), "{cleaned:?}");
        assert!(kept, "{fake} of a live supervisor was removed");
    }
}
