//! How the binaries were built: `build` of report.json and bench.json.

use serde::{Deserialize, Serialize};

/// The compiler flags of this build (the workspace's binaries are built in
/// one invocation: the stack's processes', the baselines' and the
/// launcher's that writes the report).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct Build {
    /// Built with a profile (`-Cprofile-use`, `scripts/pgo-build`).
    pub profile_guided: bool,
    /// Built instrumented for one (`-Cprofile-generate`): its figures are
    /// the instrumentation's, not the stack's.
    pub instrumented: bool,
    /// RUSTFLAGS (`CARGO_ENCODED_RUSTFLAGS`), one flag an entry.
    pub rustflags: Vec<String>,
    /// The release profile's settings overridden from the environment
    /// (`CARGO_PROFILE_RELEASE_LTO=fat` is `lto=fat`); the rest are
    /// Cargo.toml's `[profile.release]`.
    pub profile_overrides: Vec<String>,
}

impl Build {
    /// This binary's build.
    pub fn current() -> Self {
        Build::from_encoded(
            env!("STILLWATER_BUILD_RUSTFLAGS"),
            env!("STILLWATER_BUILD_PROFILE_OVERRIDES"),
        )
    }

    /// From cargo's encoded flags and the profile's overrides (each
    /// separated by 0x1f).
    pub fn from_encoded(rustflags: &str, profile_overrides: &str) -> Self {
        let split = |encoded: &str| -> Vec<String> {
            encoded
                .split('\u{1f}')
                .filter(|f| !f.is_empty())
                .map(str::to_string)
                .collect()
        };
        let rustflags = split(rustflags);
        let has = |flag: &str| {
            rustflags
                .iter()
                .any(|f| f.contains(flag) || f.contains(&flag.replace('-', "_")))
        };
        Build {
            profile_guided: has("profile-use"),
            instrumented: has("profile-generate"),
            rustflags,
            profile_overrides: split(profile_overrides),
        }
    }

    /// Whole-program LTO (`lto=fat` or `lto=true` in the overrides).
    pub fn fat_lto(&self) -> bool {
        self.profile_overrides
            .iter()
            .any(|o| matches!(o.as_str(), "lto=fat" | "lto=true"))
    }

    /// The warning a report of this build carries: an instrumented
    /// build's figures are not the stack's.
    pub fn warning(&self) -> Option<String> {
        self.instrumented.then(|| {
            "built instrumented (-Cprofile-generate): these are the instrumentation's \
             figures, not the stack's"
                .to_string()
        })
    }

    /// A few words for the printed table.
    pub fn name(&self) -> &'static str {
        match (self.instrumented, self.profile_guided, self.fat_lto()) {
            (true, _, _) => "instrumented build",
            (false, true, true) => "profile-guided build, fat LTO",
            (false, true, false) => "profile-guided build",
            (false, false, true) => "release build, fat LTO",
            (false, false, false) => "release build",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_flags_say_how_it_was_built() {
        let plain = Build::from_encoded("", "");
        assert_eq!(plain.name(), "release build");
        assert!(plain.rustflags.is_empty() && plain.profile_overrides.is_empty());
        let pgo = Build::from_encoded(
            "-Ctarget-cpu=native\u{1f}-Cprofile-use=/x/merged.profdata",
            "",
        );
        assert!(pgo.profile_guided && !pgo.instrumented && !pgo.fat_lto());
        assert_eq!(pgo.rustflags.len(), 2);
        assert_eq!(pgo.name(), "profile-guided build");
        let deploy = Build::from_encoded(
            "-Cprofile-use=/x/merged.profdata",
            "lto=fat\u{1f}codegen_units=1",
        );
        assert_eq!(deploy.profile_overrides, ["lto=fat", "codegen_units=1"]);
        assert_eq!(deploy.name(), "profile-guided build, fat LTO");
        let thin = Build::from_encoded("", "lto=thin");
        assert_eq!(thin.name(), "release build");
        let gen = Build::from_encoded("-C\u{1f}profile_generate=/x/profiles", "lto=fat");
        assert!(gen.instrumented);
        assert_eq!(gen.name(), "instrumented build");
        assert!(gen.warning().unwrap().contains("instrumented"));
        assert_eq!(deploy.warning(), None);
    }
}
