//! The MPCFormer planner: each step, query the social model and solve the socially-aware MPC
//! with the fast solver ([`crate::mpc::fast`]); apply the first control. Generic over the
//! [`SocialModel`], so the learned model and the physics-only ablation share everything else.
//!
//! When no plan is feasible, the fallback is a minimal-risk manoeuvre: the same MPC re-solved
//! with the lane change aborted, braking allowed to the physical limit and the safety margins
//! reduced ([`MpcSettings::minimal_risk`]), which may still steer away or brake only as hard as
//! needed (a follower is a neighbour too); only when that is infeasible too does the planner
//! brake in lane ([`super::fallback`]).

use super::fallback::mpc_brake_in_lane;
use crate::dynamics::{Control, SocialNorms, EGO};
use crate::model::{PhysicsModel, SocialModel};
use crate::mpc::{plan_fast, FastSolver, FastStats, MpcSettings, SettingsError};

use super::{PlanStats, SearchStats};
use crate::scene::Scene;

use super::{FallbackReason, PlanOutcome, PlanStatus, Planner, PlannerContext, PlannerError, PlannerOptions, MPCFORMER, MPCFORMER_PHYSICS};
use crate::model::onnx::OnnxSocialModel;

/// The MPC settings of an MPCFormer planner under `ctx`: `opts.mpc` with the context's
/// desired speed, one episode per core. (Its step is the model step by construction,
/// [`MpcSettings::dt`]; the scenario's planning interval is checked against it at load.)
fn mpc_settings(ctx: &PlannerContext, opts: &PlannerOptions) -> MpcSettings {
    MpcSettings { parallel: false, v_des_mps: ctx.desired_speed_setting_mps, ..opts.mpc.clone() }
}

/// The registry's builder of `mpcformer-physics`: the MPC over the physics-only model.
pub(crate) fn build_physics(ctx: &PlannerContext, opts: &PlannerOptions) -> Result<Box<dyn Planner>, PlannerError> {
    let name = MPCFORMER_PHYSICS;
    let mpc = mpc_settings(ctx, opts);
    Ok(Box::new(MpcFormerPlanner::physics(mpc).map_err(|source| PlannerError::Settings { name: name.into(), source })?))
}

/// The registry's builder of `mpcformer`: the MPC over the learned model of `opts.model_file`.
pub(crate) fn build_learned(ctx: &PlannerContext, opts: &PlannerOptions) -> Result<Box<dyn Planner>, PlannerError> {
    let name = MPCFORMER;
    let mpc = mpc_settings(ctx, opts);
    let model = OnnxSocialModel::load(&opts.model_file, Default::default()).map_err(|source| {
        let hint = match crate::tools::project_root() {
            Err(e) if opts.model_file.is_relative() => format!("; {e}"),
            _ => String::new(),
        };
        PlannerError::Model { name: name.to_string(), file: opts.model_file.clone(), hint, source }
    })?;
    // The MPC must integrate with the axle distances the model was trained with.
    let mpc = MpcSettings { geom: model.info().geometry, ..mpc };
    Ok(Box::new(MpcFormerPlanner::new(model, mpc).map_err(|source| PlannerError::Settings { name: name.into(), source })?))
}

/// The fast solver's timings and counts as the planner-generic [`PlanStats`].
fn plan_stats(s: &FastStats) -> PlanStats {
    PlanStats {
        model_ms: s.model_ms,
        solve_ms: s.mpc_ms,
        deadline_cut: s.deadline_cut,
        search: Some(SearchStats {
            nodes: s.nodes,
            candidates: s.candidates,
            candidate_solves: s.candidate_solves,
            rounds: s.rounds,
            enumerated: s.enumerated,
        }),
    }
}

/// MPCFormer over a social model `M`.
#[derive(Debug)]
pub struct MpcFormerPlanner<M: SocialModel> {
    model: M,
    settings: MpcSettings,
    solver: FastSolver,
    /// The settings of the minimal-risk re-solve (`None`: off), deadline set per step.
    minimal_risk: Option<MpcSettings>,
    previous: Option<Vec<Control>>,
    last_delta: Option<f64>,
    /// Planning steps taken since construction.
    pub steps: usize,
    /// Steps that used a fallback since construction (minimal-risk plans included).
    pub fallbacks: usize,
    /// Of those, steps whose fallback was a minimal-risk plan.
    pub minimal_risk_plans: usize,
}

impl MpcFormerPlanner<PhysicsModel> {
    /// The `mpcformer-physics` ablation with the default physics model.
    pub fn physics(settings: MpcSettings) -> Result<Self, SettingsError> {
        let model = PhysicsModel { geom: settings.geom, ..PhysicsModel::default() };
        Self::new(model, settings)
    }
}

impl<M: SocialModel> MpcFormerPlanner<M> {
    /// A planner over `model`; validates `settings`.
    pub fn new(model: M, settings: MpcSettings) -> Result<Self, SettingsError> {
        settings.validate()?;
        let minimal_risk = settings.minimal_risk.then(|| settings.minimal_risk(settings.deadline_ms));
        Ok(Self {
            model,
            settings,
            solver: FastSolver::default(),
            minimal_risk,
            previous: None,
            last_delta: None,
            steps: 0,
            fallbacks: 0,
            minimal_risk_plans: 0,
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &MpcSettings {
        &self.settings
    }

    /// The social model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// How the QPs so far were answered (Clarabel builds and updates, active-set solves).
    pub fn qp_counts(&self) -> crate::mpc::qp::QpCounts {
        self.solver.qp_counts()
    }

    /// Reference plan: the previous plan shifted by one step (last control repeated), or zeros.
    fn reference(&self) -> Vec<Control> {
        let n = self.settings.horizon_steps;
        match &self.previous {
            Some(p) if p.len() == n => {
                let mut r: Vec<Control> = p[1..].to_vec();
                r.push(p[n - 1]);
                r
            }
            _ => vec![Control::zeros(); n],
        }
    }

    fn fallback(&mut self, scene: &Scene, reason: FallbackReason, stats: FastStats) -> PlanOutcome {
        self.fallbacks += 1;
        self.previous = None;
        let control =
            if scene.vehicles[EGO].is_some() { mpc_brake_in_lane(scene, &self.settings) } else { Control::new(-self.settings.fallback_decel, 0.0) };
        self.last_delta = Some(control[1]);
        PlanOutcome {
            control,
            status: PlanStatus::Fallback(reason),
            cost: None,
            planned_controls: Vec::new(),
            planned_ego: Vec::new(),
            social_norms: SocialNorms::default(),
            stats: plan_stats(&stats),
        }
    }
}

impl<M: SocialModel> Planner for MpcFormerPlanner<M> {
    fn config(&self) -> serde_json::Value {
        serde_json::json!({ "mpc": self.settings, "model": self.model.config() })
    }

    fn name(&self) -> &str {
        self.model.planner_name()
    }

    fn plan(&mut self, scene: &Scene) -> PlanOutcome {
        self.steps += 1;
        let t0 = std::time::Instant::now();
        if let Err(e) = scene.validate() {
            return self.fallback(scene, FallbackReason::BadScene(e.to_string()), FastStats::default());
        }
        let u_ref = self.reference();
        let out = match plan_fast(&mut self.solver, &self.model, scene, &self.settings, &u_ref, self.last_delta) {
            Ok(o) => o,
            Err(e) => return self.fallback(scene, FallbackReason::ModelFailed(e.to_string()), FastStats::default()),
        };
        let (Some(chosen), Some(problem), Some(social)) = (out.chosen, out.problem, out.social) else {
            return self.minimal_risk(scene, &u_ref, out.stats, t0);
        };
        self.outcome(scene, chosen, problem, social, out.stats, false)
    }

    fn reset(&mut self) {
        self.previous = None;
        self.last_delta = None;
    }
}

impl<M: SocialModel> MpcFormerPlanner<M> {
    /// The fallback when the nominal problem had no feasible plan: the minimal-risk re-solve
    /// (within what is left of the step's deadline, at least a quarter of it), else brake in lane.
    fn minimal_risk(&mut self, scene: &Scene, u_ref: &[Control], mut stats: FastStats, t0: std::time::Instant) -> PlanOutcome {
        let Some(mr) = self.minimal_risk.as_mut() else { return self.fallback(scene, FallbackReason::NoFeasibleCandidate, stats) };
        let deadline = self.settings.deadline_ms;
        mr.deadline_ms = if deadline > 0.0 { (deadline - t0.elapsed().as_secs_f64() * 1e3).max(0.25 * deadline) } else { 0.0 };
        let out = plan_fast(&mut self.solver, &self.model, scene, mr, u_ref, self.last_delta);
        let out = match out {
            Ok(o) => o,
            Err(e) => return self.fallback(scene, FallbackReason::ModelFailed(e.to_string()), stats),
        };
        stats.model_ms += out.stats.model_ms;
        stats.mpc_ms += out.stats.mpc_ms;
        stats.candidate_solves += out.stats.candidate_solves;
        stats.rounds += out.stats.rounds;
        stats.deadline_cut |= out.stats.deadline_cut;
        stats.nodes += out.stats.nodes;
        stats.enumerated |= out.stats.enumerated;
        match (out.chosen, out.problem, out.social) {
            (Some(chosen), Some(problem), Some(social)) => {
                self.fallbacks += 1;
                self.minimal_risk_plans += 1;
                self.outcome(scene, chosen, problem, social, stats, true)
            }
            _ => self.fallback(scene, FallbackReason::NoFeasibleCandidate, stats),
        }
    }

    /// The plan of a solved problem (nominal, or the minimal-risk re-solve).
    fn outcome(
        &mut self,
        scene: &Scene,
        chosen: crate::mpc::fast::CandidateResult,
        problem: crate::mpc::MpcProblem,
        social: crate::dynamics::SocialMatrices,
        stats: FastStats,
        minimal_risk: bool,
    ) -> PlanOutcome {
        let u = &chosen.solution.u;
        let controls: Vec<Control> = u.chunks(2).map(|c| Control::new(c[0], c[1])).collect();
        let planned_ego = (1..=problem.n).map(|k| problem.pred.state(k, u).fixed_rows::<4>(0).into_owned()).collect();
        self.previous = Some(controls.clone());
        self.last_delta = Some(controls[0][1]);
        let manoeuvre = chosen.describe();
        PlanOutcome {
            control: controls[0],
            status: if minimal_risk { PlanStatus::MinimalRisk { manoeuvre } } else { PlanStatus::Solved { manoeuvre } },
            cost: Some(chosen.solution.cost),
            planned_controls: controls,
            planned_ego,
            social_norms: social.norms(&scene.mask()),
            stats: plan_stats(&stats),
        }
    }
}
