//! How the measured binaries were built: bench.json's `build`.

use serde::Serialize;

/// The compiler flags of this build (the workspace's binaries are built in
/// one invocation: the stack's, the baselines' and this one's).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Build {
    /// Built with a profile (`-Cprofile-use`, `scripts/pgo-build`).
    pub profile_guided: bool,
    /// Built instrumented for one (`-Cprofile-generate`): its figures are
    /// the instrumentation's, not the stack's.
    pub instrumented: bool,
    /// RUSTFLAGS (`CARGO_ENCODED_RUSTFLAGS`), one flag an entry.
    pub rustflags: Vec<String>,
}

impl Build {
    /// This binary's build.
    pub fn current() -> Self {
        Build::from_encoded(env!("STILLWATER_BUILD_RUSTFLAGS"))
    }

    /// From cargo's encoded flags (separated by 0x1f).
    pub fn from_encoded(encoded: &str) -> Self {
        let rustflags: Vec<String> = encoded
            .split('\u{1f}')
            .filter(|f| !f.is_empty())
            .map(str::to_string)
            .collect();
        let has = |flag: &str| {
            rustflags
                .iter()
                .any(|f| f.contains(flag) || f.contains(&flag.replace('-', "_")))
        };
        Build {
            profile_guided: has("profile-use"),
            instrumented: has("profile-generate"),
            rustflags,
        }
    }

    /// One word for the printed table.
    pub fn name(&self) -> &'static str {
        match (self.instrumented, self.profile_guided) {
            (true, _) => "instrumented build",
            (false, true) => "profile-guided build",
            (false, false) => "release build",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_flags_say_how_it_was_built() {
        let plain = Build::from_encoded("");
        assert_eq!(plain.name(), "release build");
        assert!(plain.rustflags.is_empty());
        let pgo = Build::from_encoded("-Ctarget-cpu=native\u{1f}-Cprofile-use=/x/merged.profdata");
        assert!(pgo.profile_guided && !pgo.instrumented);
        assert_eq!(pgo.rustflags.len(), 2);
        assert_eq!(pgo.name(), "profile-guided build");
        let gen = Build::from_encoded("-C\u{1f}profile_generate=/x/profiles");
        assert!(gen.instrumented);
        assert_eq!(gen.name(), "instrumented build");
    }
}
