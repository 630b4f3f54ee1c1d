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
//!
//! The key file also records what was saved: the FNV-1a hash and the length of the state file's
//! bytes. A lookup whose key matches but whose state file does not (swapped with another state,
//! truncated, emptied, overwritten) is [`Lookup::Bad`]: the caller rebuilds that state once and
//! says so, never loads it. A save that fails leaves no scratch file behind ([`Scratch`]), and
//! scratch files of processes that no longer run are removed when the next state is saved.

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
        let mut text = format!("mpcformer warm state {KEY_VERSION}\nsumo {version}\ncase {case}\nseed {seed}\nwarmup_s {warmup_s}\n");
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

/// The version of the key files' format: 2 added the state file's content hash (states of
/// version 1 are misses, so they are rebuilt and checked from then on).
pub(crate) const KEY_VERSION: u32 = 2;

/// What the warm-state method contributes to a sweep's configuration fingerprint: how states
/// are saved (the arguments that decide what they carry) and how they are checked on load.
pub(crate) fn fingerprint_part() -> String {
    serde_json::json!({
        "key_version": KEY_VERSION,
        "save_args": SAVE_ARGS.join(" "),
        "checked": "key = SUMO version, case, seed, warm-up and input file contents; state = FNV-1a of its bytes",
    })
    .to_string()
}

/// What a lookup found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Lookup {
    /// The state of exactly this key, its bytes as saved.
    Hit(PathBuf),
    /// No state of this key.
    Miss,
    /// A key file of this key whose state file is not what was saved (why): rebuild it.
    Bad { state: PathBuf, why: String },
}

/// A state file being saved: removed when dropped unless [`WarmStates::commit`] moved it into
/// place, so a failed save leaves nothing behind.
#[derive(Debug)]
pub(crate) struct Scratch {
    path: PathBuf,
}

impl Scratch {
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The `state ...` line of a key file: the hash and length of the state's bytes.
fn state_record(bytes: &[u8]) -> String {
    format!("state fnv1a64 {:016x} bytes {}\n", fnv1a64(bytes), bytes.len())
}

/// SUMO arguments that make the warm-up save what a state needs to continue exactly (the
/// random number generators) at full precision.
pub(crate) const SAVE_ARGS: [&str; 4] = ["--save-state.rng", "true", "--save-state.precision", "17"];

/// Sets SUMO option `name` to `value` in `args`: replaces its value where it is given, else
/// appends it.
pub(crate) fn set_option(args: &mut Vec<String>, name: &str, value: &str) {
    match args.iter().position(|a| a == name) {
        Some(i) if i + 1 < args.len() => args[i + 1] = value.to_string(),
        _ => args.extend([name.to_string(), value.to_string()]),
    }
}

/// `args` with the simulation starting from `state` at `time_s` (its save time).
pub(crate) fn load_args(args: &[String], state: &Path, time_s: f64) -> Vec<String> {
    let mut out = args.to_vec();
    set_option(&mut out, "--begin", &time_s.to_string());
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

    /// The state file of `key`: a hit only when the key file holds exactly this key and the
    /// state file's bytes are those it records.
    pub(crate) fn lookup(&self, key: &WarmKey) -> Lookup {
        let Ok(stored) = std::fs::read_to_string(self.key_file(key)) else { return Lookup::Miss };
        let Some(record) = stored.strip_prefix(&key.text) else { return Lookup::Miss };
        let state = self.state_file(key);
        let bad = |why: String| Lookup::Bad { state: state.clone(), why };
        let bytes = match std::fs::read(&state) {
            Ok(b) => b,
            Err(e) => return bad(format!("its state file cannot be read ({e})")),
        };
        let found = state_record(&bytes);
        if record == found {
            Lookup::Hit(state)
        } else if record.starts_with("state ") {
            bad(format!(
                "its contents are not the state saved for this case and seed (key file {}: {}, file: {})",
                self.key_file(key).display(),
                record.trim_end(),
                found.trim_end()
            ))
        } else {
            bad(format!("its key file {} records no state hash", self.key_file(key).display()))
        }
    }

    /// A fresh path to save a state of `key` to, before [`WarmStates::commit`] (workers that
    /// save the same key at once each write their own file). Scratch files of processes that
    /// have ended (killed during a save) are removed first.
    pub(crate) fn scratch_file(&self, key: &WarmKey) -> std::io::Result<Scratch> {
        std::fs::create_dir_all(&self.dir)?;
        self.clear_stale_scratch();
        let unique = format!("{:016x}.{}.{:?}.tmp.xml.gz", key.hash, std::process::id(), std::thread::current().id());
        Ok(Scratch { path: self.dir.join(unique.replace(['(', ')'], "")) })
    }

    /// Removes `*.<pid>.*.tmp.xml.gz` files whose process no longer runs (Linux: `/proc`).
    fn clear_stale_scratch(&self) {
        if !Path::new("/proc/self").exists() {
            return;
        }
        let Ok(entries) = std::fs::read_dir(&self.dir) else { return };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some(stem) = name.strip_suffix(".tmp.xml.gz") else { continue };
            let pid = stem.split('.').nth(1).and_then(|p| p.parse::<u32>().ok());
            if let Some(pid) = pid {
                if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }

    /// Moves a saved `scratch` state into place under `key`, then writes its key file with the
    /// state's hash (an atomic rename each: a reader sees the old state, none, or the new one;
    /// a state is found only through a key file written after it) and returns its path.
    pub(crate) fn commit(&self, key: &WarmKey, scratch: Scratch) -> std::io::Result<PathBuf> {
        let state = self.state_file(key);
        let bytes = std::fs::read(scratch.path())?;
        // The key file first goes: a crash between the two renames leaves a miss, not a
        // stale key over a new state.
        match std::fs::remove_file(self.key_file(key)) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
            _ => {}
        }
        std::fs::rename(scratch.path(), &state)?;
        let text = format!("{}{}", key.text, state_record(&bytes));
        crate::tools::write_atomic(&self.key_file(key), text.as_bytes())?;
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
        assert_eq!(cache.lookup(&a), Lookup::Miss);
        let scratch = cache.scratch_file(&a).unwrap();
        std::fs::write(scratch.path(), "state").unwrap();
        let stored = cache.commit(&a, scratch).unwrap();
        assert_eq!(cache.lookup(&a), Lookup::Hit(stored.clone()));
        assert_eq!(cache.lookup(&b), Lookup::Miss);
        // The state's bytes are checked against the hash its key file records.
        std::fs::write(&stored, "other").unwrap();
        assert!(matches!(cache.lookup(&a), Lookup::Bad { ref why, .. } if why.contains("not the state saved")), "{:?}", cache.lookup(&a));
        std::fs::write(&stored, "state").unwrap();
        assert_eq!(cache.lookup(&a), Lookup::Hit(stored.clone()));
        // A key file that does not hold the full key (a collision, a truncated write) is a miss.
        std::fs::write(cache.key_file(&a), "something else").unwrap();
        assert_eq!(cache.lookup(&a), Lookup::Miss);
        // A key file of the first version (no state hash) is a miss too: its key text differs.
        std::fs::write(cache.key_file(&a), a.text.replace("warm state 2", "warm state 1")).unwrap();
        assert_eq!(cache.lookup(&a), Lookup::Miss);
    }

    #[test]
    fn a_failed_save_leaves_no_scratch_file_and_stale_ones_are_cleared() {
        let dir = tempfile::tempdir().unwrap();
        let cache = WarmStates::new(dir.path());
        let key = WarmKey::new("SUMO 1.28.0", "case1", 7, 180.0, &[]).unwrap();
        let scratch = cache.scratch_file(&key).unwrap();
        std::fs::write(scratch.path(), "half a state").unwrap();
        // The state's place is taken by a folder: the rename fails.
        std::fs::create_dir_all(cache.state_file(&key).join("x")).unwrap();
        assert!(cache.commit(&key, scratch).is_err());
        let left: Vec<String> = std::fs::read_dir(dir.path()).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
        assert!(left.iter().all(|n| !n.ends_with(".tmp.xml.gz")), "{left:?}");
        // A scratch file of a process that has ended is removed by the next save.
        let dead = dir.path().join(format!("{:016x}.{}.ThreadId1.tmp.xml.gz", key.hash, u32::MAX - 1));
        std::fs::write(&dead, "killed mid-save").unwrap();
        drop(cache.scratch_file(&key).unwrap());
        assert!(!dead.exists());
    }

    #[test]
    fn load_args_replace_the_begin_time() {
        let args: Vec<String> = ["-n", "net.xml", "--begin", "0", "--seed", "3"].iter().map(|s| s.to_string()).collect();
        let l = load_args(&args, Path::new("/s/state.xml.gz"), 180.0);
        assert_eq!(&l[..6], &["-n", "net.xml", "--begin", "180", "--seed", "3"]);
        assert!(l.ends_with(&["--load-state".to_string(), "/s/state.xml.gz".to_string()]));
    }
}
