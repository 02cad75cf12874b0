//! `lidarflow eval-traj`: a trajectory against its ground truth, as ATE and RPE.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use lidarflow_register::traj::{self, Ate, Rpe};
use lidarflow_register::Pose;

use crate::ConfigError;

/// Arguments of `lidarflow eval-traj`.
#[derive(clap::Args)]
pub struct EvalTrajArgs {
    /// The estimated trajectory (a mapper's `trajectory` file).
    pub estimate: PathBuf,
    /// The ground truth (e.g. `lidarflow sim`'s trajectory.tum).
    pub truth: PathBuf,
    /// Format of both files: tum (timestamped; paired by time, truth interpolated) or
    /// kitti (no times; paired line by line). By default told by the extension
    /// (.txt = kitti, anything else tum).
    #[arg(long)]
    pub format: Option<String>,
    /// RPE segment length, metres of travelled path.
    #[arg(long, default_value_t = 10.0)]
    pub segment_m: f64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Reads `path` as TUM (times in ns) or KITTI (index i gets time i seconds).
fn read(path: &Path, kitti: bool) -> anyhow::Result<Vec<(u64, Pose)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let what = || {
        format!(
            "{} is not a {} trajectory",
            path.display(),
            if kitti { "KITTI" } else { "TUM" }
        )
    };
    if kitti {
        let poses = traj::parse_kitti(&text).with_context(what)?;
        Ok(poses
            .into_iter()
            .enumerate()
            .map(|(i, p)| (i as u64 * 1_000_000_000, p))
            .collect())
    } else {
        traj::parse_tum(&text).with_context(what)
    }
}

/// Evaluates and prints; errors in the inputs are the user's to fix (exit 2).
pub fn eval_traj(args: &EvalTrajArgs) -> anyhow::Result<ExitCode> {
    let kitti = match args.format.as_deref() {
        Some("kitti") => true,
        Some("tum") => false,
        Some(other) => {
            return Err(ConfigError(format!("--format {other}: expected tum or kitti")).into())
        }
        None => args.estimate.extension().is_some_and(|e| e == "txt"),
    };
    let est = read(&args.estimate, kitti).map_err(|e| ConfigError(format!("{e:#}")))?;
    let truth = read(&args.truth, kitti).map_err(|e| ConfigError(format!("{e:#}")))?;
    if kitti && est.len() != truth.len() {
        return Err(ConfigError(format!(
            "KITTI trajectories are paired line by line, but {} has {} poses and {} has {}",
            args.estimate.display(),
            est.len(),
            args.truth.display(),
            truth.len()
        ))
        .into());
    }
    let ate = traj::ate_rmse(&est, &truth).map_err(|e| ConfigError(e.to_string()))?;
    let rpe = traj::rpe_percent(&est, &truth, args.segment_m);
    if args.json {
        println!(
            "{}",
            json(args, est.len(), truth.len(), &ate, rpe.as_ref().ok())
        );
    } else {
        println!(
            "estimate  {} ({} poses)\ntruth     {} ({} poses)\npaired    {} poses",
            args.estimate.display(),
            est.len(),
            args.truth.display(),
            truth.len(),
            ate.pairs
        );
        println!(
            "ATE       rmse {:.4} m, mean {:.4} m, max {:.4} m (after the rigid alignment that fits best)",
            ate.rmse_m, ate.mean_m, ate.max_m
        );
        match &rpe {
            Ok(r) => println!(
                "RPE       {:.3} % translation, {:.5} deg/m rotation ({} segments of {} m)",
                r.translation_percent, r.rotation_deg_per_m, r.segments, r.segment_m
            ),
            Err(e) => println!("RPE       not computed: {e}"),
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn json(args: &EvalTrajArgs, n_est: usize, n_truth: usize, ate: &Ate, rpe: Option<&Rpe>) -> String {
    let rpe = rpe.map_or(serde_json::Value::Null, |r| {
        serde_json::json!({
            "translation_percent": r.translation_percent,
            "rotation_deg_per_m": r.rotation_deg_per_m,
            "segments": r.segments,
            "segment_m": r.segment_m,
        })
    });
    serde_json::json!({
        "estimate": args.estimate.display().to_string(),
        "truth": args.truth.display().to_string(),
        "estimate_poses": n_est,
        "truth_poses": n_truth,
        "pairs": ate.pairs,
        "ate": { "rmse_m": ate.rmse_m, "mean_m": ate.mean_m, "max_m": ate.max_m },
        "rpe": rpe,
    })
    .to_string()
}
