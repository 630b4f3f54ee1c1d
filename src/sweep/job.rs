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
    episode_seed_of_key(base_seed, case_index as u64, episode)
}

/// The seed of episode `episode` of the case whose seed key is `case_key`: a named case's key
/// is its position in the sweep's case list ([`episode_seed`]), a grid cell's is
/// [`crate::traffic::GridCell::seed_key`] (made of its values alone, so a cell's seeds do not
/// depend on the grid's other cells or their order).
pub fn episode_seed_of_key(base_seed: u64, case_key: u64, episode: u32) -> u64 {
    mix(mix(mix(base_seed) ^ case_key) ^ episode as u64) % (1 << 31)
}

/// Every job of the sweep in its canonical order (case, then episode, then planner), then
/// restricted to `shard`; each case's seeds from its position in `cases`.
pub fn plan_jobs(cases: &[String], planners: &[String], episodes: u32, base_seed: u64, shard: Shard) -> Vec<Job> {
    let keyed: Vec<(String, u64)> = cases.iter().enumerate().map(|(i, c)| (c.clone(), i as u64)).collect();
    plan_jobs_keyed(&keyed, planners, episodes, base_seed, shard)
}

/// [`plan_jobs`] with each case's seed key given: (case, key) ([`episode_seed_of_key`]).
pub fn plan_jobs_keyed(cases: &[(String, u64)], planners: &[String], episodes: u32, base_seed: u64, shard: Shard) -> Vec<Job> {
    let mut all = Vec::with_capacity(cases.len() * planners.len() * episodes as usize);
    for (case, key) in cases {
        for episode in 0..episodes {
            let seed = episode_seed_of_key(base_seed, *key, episode);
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

    /// Issue 29: a grid cell's seeds come from its values, whatever else the grid holds; the
    /// named cases keep the seeds they always had.
    #[test]
    fn grid_cells_seed_by_their_values_and_named_cases_by_their_position() {
        use crate::traffic::Grid;
        let keyed = |g: &Grid| g.cells().iter().map(|c| (c.name(), c.seed_key())).collect::<Vec<_>>();
        let small = plan_jobs_keyed(&keyed(&Grid::parse("0.4,0.6", "0.5").unwrap()), &names(&["pas"]), 2, 101, Shard::ALL);
        let big = plan_jobs_keyed(&keyed(&Grid::parse("0.8,0.6,0.2", "1,0.5").unwrap()), &names(&["pas"]), 2, 101, Shard::ALL);
        let seeds = |jobs: &[Job], case: &str| jobs.iter().filter(|j| j.case == case).map(|j| j.seed).collect::<Vec<_>>();
        assert_eq!(seeds(&small, "vc0.60_agg0.50"), seeds(&big, "vc0.60_agg0.50"));
        assert_ne!(seeds(&small, "vc0.60_agg0.50"), seeds(&small, "vc0.40_agg0.50"));
        assert_ne!(seeds(&small, "vc0.60_agg0.50")[0], seeds(&small, "vc0.60_agg0.50")[1]);
        assert!(big.iter().all(|j| j.seed < (1 << 31)));
        // Pinned: the seeds of the scenario's cases are those of the committed Table 9 run
        // (scenarios/results/table9: base seed 101, case2 #1 and case3 #7).
        assert_eq!(episode_seed(101, 1, 1), 1_532_884_407);
        assert_eq!(episode_seed_of_key(101, 2, 7), 507_468_649);
        assert_eq!(plan_jobs(&names(&["a", "b"]), &names(&["pas"]), 2, 101, Shard::ALL)[3].seed, 1_532_884_407);
    }

    #[test]
    fn shard_parsing() {
        assert_eq!(Shard::parse("2/5"), Ok(Shard { index: 2, count: 5 }));
        assert!(Shard::parse("5/5").is_err());
        assert!(Shard::parse("1").is_err());
        assert!(Shard::parse("a/2").is_err());
    }
}
