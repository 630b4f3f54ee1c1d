//! Warm states: the warmed-up traffic of a (case, seed) saved once with SUMO's `saveState` and
//! loaded with `--load-state` for every later episode (or environment reset) of it, so that the
//! warm-up is paid once per (case, seed) instead of once per episode.
//!
//! An episode with warm states always starts from the loaded state, also the first time (warm
//! up, save, then load the file just written): a (case, seed) therefore gives the same traffic
//! whether its state came from the cache or was computed now, and the cache is never a source
//! of truth. SUMO's state file (positions and speeds at 17 decimals, the random number
//! generators) does not carry lane changes in progress (`--lanechange.duration`): a simulation
//! continued from its state differs from one that ran on within a second. So an episode without
//! warm states makes the same round trip through a state file (`EpisodeRunner::warm_up`), and the
//! traffic is the same with or without warm states.
//!
//! A state is found by its key, everything SUMO is given: the SUMO version, the case,
//! the seed, the warm-up time and the command line with every file in it (network, routes, the
//! world's additional files) replaced by a hash of its contents. The key is stored beside the
//! state and compared in full on lookup, so a changed world, a different SUMO or a hash collision
//! is a miss, never a wrong state.

use std::path::{Path, PathBuf};

use crate::tools::fnv1a64;

/// A directory of warm states.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WarmStates {
    dir: PathBuf,
}

/// What identifies one warm state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WarmKey {
    /// The full key (compared on lookup).
    text: String,
    /// FNV-1a of `text`: the file name.
    hash: u64,
}

impl WarmKey {
    /// The key of the state reached after `warmup_s` with SUMO `version` run with `args`
    /// (arguments naming a file stand for its contents).
    pub fn new(version: &str, case: &str, seed: u64, warmup_s: f64, args: &[String]) -> std::io::Result<Self> {
        let mut text = format!("mpcformer warm state 1\nsumo {version}\ncase {case}\nseed {seed}\nwarmup_s {warmup_s}\n");
        for a in args {
            let p = Path::new(a);
            if p.is_file() {
                let bytes = std::fs::read(p)?;
                text.push_str(&format!("file {:016x} {}\n", fnv1a64(&bytes), bytes.len()));
            } else {
                text.push_str(&format!("arg {a}\n"));
            }
        }
        // FNV-1a: collisions are caught by the full key.
        let hash = fnv1a64(text.as_bytes());
        Ok(Self { text, hash })
    }
}

/// SUMO arguments that make the warm-up save what a state needs to continue exactly (the
/// random number generators) at full precision.
pub(crate) const SAVE_ARGS: [&str; 4] = ["--save-state.rng", "true", "--save-state.precision", "17"];

/// `args` with the simulation starting from `state` at `time_s` (its save time).
pub(crate) fn load_args(args: &[String], state: &Path, time_s: f64) -> Vec<String> {
    let mut out = args.to_vec();
    match out.iter().position(|a| a == "--begin") {
        Some(i) if i + 1 < out.len() => out[i + 1] = time_s.to_string(),
        _ => out.extend(["--begin".to_string(), time_s.to_string()]),
    }
    out.extend(SAVE_ARGS.iter().map(|s| s.to_string()));
    out.extend(["--load-state".to_string(), state.display().to_string()]);
    out
}

impl WarmStates {
    /// States kept in `dir` (created when the first state is stored).
    pub fn new(dir: &Path) -> Self {
        Self { dir: dir.to_path_buf() }
    }

    /// `$MPCFORMER_WARM_STATES` (one cache shared by several result directories), else
    /// `warm_states` inside the results directory `out`: nothing is written outside `--out`
    /// unless asked for.
    pub(crate) fn default_dir(out: &Path) -> PathBuf {
        match std::env::var_os("MPCFORMER_WARM_STATES") {
            Some(d) if !d.is_empty() => PathBuf::from(d),
            _ => out.join("warm_states"),
        }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn state_file(&self, key: &WarmKey) -> PathBuf {
        self.dir.join(format!("{:016x}.state.xml.gz", key.hash))
    }
    fn key_file(&self, key: &WarmKey) -> PathBuf {
        self.dir.join(format!("{:016x}.key", key.hash))
    }

    /// The state file of `key`, if stored with exactly this key.
    pub(crate) fn lookup(&self, key: &WarmKey) -> Option<PathBuf> {
        let stored = std::fs::read_to_string(self.key_file(key)).ok()?;
        let state = self.state_file(key);
        (stored == key.text && state.is_file()).then_some(state)
    }

    /// A fresh path to save a state of `key` to, before [`WarmStates::commit`] (workers that
    /// save the same key at once each write their own file).
    pub(crate) fn scratch_file(&self, key: &WarmKey) -> std::io::Result<PathBuf> {
        std::fs::create_dir_all(&self.dir)?;
        let unique = format!("{:016x}.{}.{:?}.tmp.xml.gz", key.hash, std::process::id(), std::thread::current().id());
        Ok(self.dir.join(unique.replace(['(', ')'], "")))
    }

    /// Moves a saved `scratch` state into place under `key`, then writes its key file (an atomic
    /// rename each: a reader sees the old state, none, or the new one; a state is found only
    /// through a key file written after it) and returns its path.
    pub fn commit(&self, key: &WarmKey, scratch: &Path) -> std::io::Result<PathBuf> {
        let state = self.state_file(key);
        std::fs::rename(scratch, &state)?;
        crate::tools::write_atomic(&self.key_file(key), key.text.as_bytes())?;
        Ok(state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_change_with_file_contents_and_lookups_compare_the_whole_key() {
        let dir = tempfile::tempdir().unwrap();
        let routes = dir.path().join("r.xml");
        std::fs::write(&routes, "<routes/>").unwrap();
        let args = vec!["-r".to_string(), routes.display().to_string()];
        let a = WarmKey::new("SUMO 1.28.0", "case1", 7, 180.0, &args).unwrap();
        assert_eq!(a, WarmKey::new("SUMO 1.28.0", "case1", 7, 180.0, &args).unwrap(), "same inputs, same key");
        assert_ne!(a, WarmKey::new("SUMO 1.29.0", "case1", 7, 180.0, &args).unwrap(), "SUMO version");
        assert_ne!(a, WarmKey::new("SUMO 1.28.0", "case1", 8, 180.0, &args).unwrap(), "seed");
        // The path of a file does not matter, its contents do.
        let moved = dir.path().join("other.xml");
        std::fs::write(&moved, "<routes/>").unwrap();
        assert_eq!(a, WarmKey::new("SUMO 1.28.0", "case1", 7, 180.0, &["-r".to_string(), moved.display().to_string()]).unwrap());
        std::fs::write(&routes, "<routes><vehicle/></routes>").unwrap();
        let b = WarmKey::new("SUMO 1.28.0", "case1", 7, 180.0, &args).unwrap();
        assert_ne!(a, b, "route contents");

        let cache = WarmStates::new(&dir.path().join("cache"));
        assert_eq!(cache.lookup(&a), None);
        let scratch = cache.scratch_file(&a).unwrap();
        std::fs::write(&scratch, "state").unwrap();
        let stored = cache.commit(&a, &scratch).unwrap();
        assert_eq!(cache.lookup(&a), Some(stored.clone()));
        assert_eq!(cache.lookup(&b), None);
        // A key file that does not hold the full key (a collision, a truncated write) is a miss.
        std::fs::write(cache.key_file(&a), "something else").unwrap();
        assert_eq!(cache.lookup(&a), None);
    }

    #[test]
    fn load_args_replace_the_begin_time() {
        let args: Vec<String> = ["-n", "net.xml", "--begin", "0", "--seed", "3"].iter().map(|s| s.to_string()).collect();
        let l = load_args(&args, Path::new("/s/state.xml.gz"), 180.0);
        assert_eq!(&l[..6], &["-n", "net.xml", "--begin", "180", "--seed", "3"]);
        assert!(l.ends_with(&["--load-state".to_string(), "/s/state.xml.gz".to_string()]));
    }
}
