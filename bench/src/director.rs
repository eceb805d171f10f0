//! Director benchmark: the time of one step of the learnt director (what `pitchcam-director`
//! does per tracks message), on a stream of ball positions at 25 fps with every camera up,
//! beside the simulator's rule-based director's step as the baseline, in one run on one core.

use std::path::PathBuf;

use pitchcam_director::{Director, DirectorModel};
use serde::Serialize;

use crate::models::{Timing, time};

#[derive(Debug, Clone, clap::Args)]
pub struct DirectorArgs {
    /// The director file (`pitchcam learn-director --model PATH`).
    #[arg(long, default_value = "models/director.model")]
    pub model: PathBuf,
    /// Whose shot lengths and cuts at play entering a penalty area: "broadcast" (which does
    /// not cut at an entry) or "simulator" (which does).
    #[arg(long, default_value = "broadcast")]
    pub profile: String,
    /// Steps timed (25 a second of play).
    #[arg(long, default_value_t = 100_000)]
    pub steps: usize,
    /// Per-step target, microseconds.
    #[arg(long, default_value_t = 50.0)]
    pub target_us: f64,
    /// Write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
pub struct DirectorResult {
    pub profile: String,
    pub steps: usize,
    pub cuts: usize,
    pub target_us: f64,
    /// One step of the learnt director (of `profile`), cuts included.
    pub learnt_step: Timing,
    /// One step of the simulator's rule-based director.
    pub rule_based_step: Timing,
    pub learnt_p99_over_target: f64,
    pub learnt_over_rule_based_p50: f64,
}

/// The ball at step `i`: play swinging from end to end along the middle, into each penalty
/// area and out.
fn ball_at(i: usize) -> [f64; 2] {
    [50.0 * (i as f64 * 0.04 * 0.05).sin(), 0.0]
}

pub fn run(args: &DirectorArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=100_000_000).contains(&args.steps),
        "--steps {}: give 1 to 100000000 steps",
        args.steps
    );
    anyhow::ensure!(
        args.target_us.is_finite() && args.target_us > 0.0,
        "--target-us must be a positive number"
    );
    let model = DirectorModel::load(&args.model)?;
    let up = vec![true; model.states.len()];
    let mut director = Director::new(model, &args.profile, 1, 0.0)
        .ok_or_else(|| anyhow::anyhow!("the director file has no {:?} profile", args.profile))?;
    let mut cuts = 0usize;
    let learnt_step = time(args.steps, |i| {
        let on = director.step(i as f64 * 0.04, Some(ball_at(i)), &up);
        cuts += usize::from(on.cut);
        on.probability
    });
    let mut rules = pitchcam_sim::Director::new(1);
    let mut state = pitchcam_sim::MatchState {
        time_secs: 0.0,
        people: Vec::new(),
        ball_m: [0.0, 0.0, 0.11],
        carrier: None,
    };
    let rule_based_step = time(args.steps, |i| {
        [state.ball_m[0], state.ball_m[1]] = ball_at(i);
        let (role, cut) = rules.step(&state, i as f64 * 0.04);
        f64::from(u8::from(cut)) + role.name().len() as f64
    });
    let result = DirectorResult {
        profile: args.profile.clone(),
        steps: args.steps,
        cuts,
        target_us: args.target_us,
        learnt_p99_over_target: learnt_step.p99_us / args.target_us,
        learnt_over_rule_based_p50: learnt_step.p50_us / rule_based_step.p50_us.max(0.001),
        learnt_step,
        rule_based_step,
    };
    let text = serde_json::to_string_pretty(&result)?;
    crate::write_then_print(args.json.as_deref(), &text)?;
    Ok(())
}
