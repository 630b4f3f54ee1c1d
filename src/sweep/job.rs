//! The deterministic list of episodes of a sweep: cases x planners x episode indices, their
//! seeds, and shards.

/// One episode to run.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Job {
    /// Case id as the scenario file names it (e.g. "case2").
    pub case: String,
    pub planner: String,
    /// 0-based index within the case.
    pub episode: u32,
    /// SUMO and planner seed. The same for every planner of a (case, episode), so planners
    /// meet identical initial traffic (as in the paper's comparison).
    pub seed: u64,
    /// Fingerprint of the configuration the episode runs under (see [`super::fingerprint`]);
    /// empty until the sweep sets it.
    pub config: String,
}

impl Job {
    /// The identity of a result row.
    pub fn key(&self) -> JobKey {
        JobKey { case: self.case.clone(), planner: self.planner.clone(), episode: self.episode }
    }
}

/// (case, planner, episode): what makes a result unique.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct JobKey {
    pub case: String,
    pub planner: String,
    pub episode: u32,
}

/// A part `index` of `count` of a sweep (`--shard i/n`, 0-based `i`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

impl Shard {
    pub(crate) const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses "i/n" with 0 <= i < n.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (i, n) = s.split_once('/').ok_or_else(|| format!("shard '{s}' is not of the form i/n"))?;
        let index: u32 = i.trim().parse().map_err(|_| format!("shard index '{i}' is not a number"))?;
        let count: u32 = n.trim().parse().map_err(|_| format!("shard count '{n}' is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("shard {index}/{count}: need 0 <= i < n"));
        }
        Ok(Self { index, count })
    }

    /// Whether the job at position `position` of the full list belongs to this shard.
    pub fn contains(self, position: usize) -> bool {
        position % self.count as usize == self.index as usize
    }
}

use crate::rng::splitmix64 as mix;

/// The seed of episode `episode` of the case at `case_index`, from the sweep's base seed.
/// Kept below 2^31 so SUMO's `--seed` (an int) takes it.
pub fn episode_seed(base_seed: u64, case_index: usize, episode: u32) -> u64 {
    mix(mix(mix(base_seed) ^ case_index as u64) ^ episode as u64) % (1 << 31)
}

/// Every job of the sweep in its canonical order (case, then episode, then planner), then
/// restricted to `shard`.
pub fn plan_jobs(cases: &[String], planners: &[String], episodes: u32, base_seed: u64, shard: Shard) -> Vec<Job> {
    let mut all = Vec::with_capacity(cases.len() * planners.len() * episodes as usize);
    for (ci, case) in cases.iter().enumerate() {
        for episode in 0..episodes {
            let seed = episode_seed(base_seed, ci, episode);
            for planner in planners {
                all.push(Job { case: case.clone(), planner: planner.clone(), episode, seed, config: String::new() });
            }
        }
    }
    all.into_iter().enumerate().filter(|(i, _)| shard.contains(*i)).map(|(_, j)| j).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn shards_partition_the_sweep_exactly() {
        let cases = names(&["case1", "case2", "case3"]);
        let planners = names(&["pas", "mpcformer"]);
        let all = plan_jobs(&cases, &planners, 5, 7, Shard::ALL);
        assert_eq!(all.len(), 30);
        let mut union = Vec::new();
        for i in 0..4 {
            union.extend(plan_jobs(&cases, &planners, 5, 7, Shard { index: i, count: 4 }));
        }
        union.sort_by_key(|j| j.key());
        let mut sorted = all.clone();
        sorted.sort_by_key(|j| j.key());
        assert_eq!(union, sorted);
    }

    #[test]
    fn planners_share_seeds_and_seeds_are_stable() {
        let jobs = plan_jobs(&names(&["c"]), &names(&["a", "b"]), 3, 1, Shard::ALL);
        assert_eq!(jobs[0].seed, jobs[1].seed);
        assert_ne!(jobs[0].seed, jobs[2].seed);
        assert_eq!(episode_seed(1, 0, 0), jobs[0].seed);
        assert!(jobs.iter().all(|j| j.seed < (1 << 31)));
        assert_eq!(plan_jobs(&names(&["c"]), &names(&["a", "b"]), 3, 1, Shard::ALL), jobs);
    }

    #[test]
    fn shard_parsing() {
        assert_eq!(Shard::parse("2/5"), Ok(Shard { index: 2, count: 5 }));
        assert!(Shard::parse("5/5").is_err());
        assert!(Shard::parse("1").is_err());
        assert!(Shard::parse("a/2").is_err());
    }
}
