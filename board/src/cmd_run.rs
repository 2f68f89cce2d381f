//! `bevloc run --config PROFILE`: the live loop. The board issue hardens it (UDP, signals,
//! affinity); this is the loop itself: a source, an initial pose per set, one JSON line per
//! pose on stdout.

use std::path::{Path, PathBuf};

use anyhow::Context;
use bevloc_capture::{FrameSet, FrameSource, ReplaySource};
use bevloc_runtime::{SimOptions, SimPath, SimSource, from_xyyaw};
use bevloc_sim::Perturbation;
use serde::Deserialize;

use crate::cli::RunArgs;
use crate::inputs::{BadInput, load_map, load_rig};
use crate::session::{localizer, open_bundle};

/// A board profile.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    pub map: PathBuf,
    pub rig: PathBuf,
    pub model: PathBuf,
    #[serde(default = "two")]
    pub threads: usize,
    pub source: SourceProfile,
}

fn two() -> usize {
    2
}

/// Where frames come from.
#[derive(Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum SourceProfile {
    /// Simulated route with ground truth and perturbed initial poses.
    Sim { frames: usize, seed: u64 },
    /// A recorded folder (bevloc-capture's replay format).
    Replay { dir: PathBuf },
}

/// Reads and checks a profile: TOML syntax and keys (toml names the key), then that every
/// file it names exists (named by key). Relative paths are relative to the profile's folder.
pub fn load_profile(path: &Path) -> anyhow::Result<Profile> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| BadInput(format!("{}: cannot read: {e}", path.display())))?;
    let mut p: Profile = toml::from_str(&text)
        .map_err(|e| BadInput(format!("{}: {}", path.display(), e.to_string().trim())))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let fix = |p: &mut PathBuf| {
        if p.is_relative() {
            *p = base.join(&*p);
        }
    };
    fix(&mut p.map);
    fix(&mut p.rig);
    fix(&mut p.model);
    if let SourceProfile::Replay { dir } = &mut p.source {
        fix(dir);
    }
    let mut named: Vec<(&str, &Path)> = vec![("map", &p.map), ("rig", &p.rig), ("model", &p.model)];
    if let SourceProfile::Replay { dir } = &p.source {
        named.push(("source.dir", dir));
    }
    for (key, file) in named {
        if !file.exists() {
            return Err(BadInput(format!(
                "{}: key `{key}`: {} does not exist",
                path.display(),
                file.display()
            ))
            .into());
        }
    }
    Ok(p)
}

pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let p = load_profile(&args.config)?;
    let map = load_map(&p.map)?;
    let (rig, _) = load_rig(Some(&p.rig))?;
    let bundle = open_bundle(&p.model)?;
    let mut source: Box<dyn FrameSource> = match &p.source {
        SourceProfile::Sim { frames, seed } => Box::new(SimSource::new(
            &map,
            &rig,
            SimOptions {
                seed: *seed,
                path: SimPath::Route {
                    frames: *frames,
                    spacing_m: 1.0,
                },
                perturbation: Perturbation::PAPER,
                period_ns: 100_000_000,
            },
        )?),
        SourceProfile::Replay { dir } => {
            Box::new(ReplaySource::open(dir).map_err(|e| BadInput(e.to_string()))?)
        }
    };
    let mut loc = localizer(&bundle, &rig, &map, source.streams(), p.threads)?;
    let mut set = FrameSet::new(source.streams())?;
    let mut i = 0u64;
    loop {
        match source.next_set(&mut set) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => {
                // Reported, not dropped silently; the loop goes on with the next set.
                log::error!("set {i}: {e}");
                println!("{}", serde_json::json!({"set": i, "error": e.to_string()}));
                i += 1;
                continue;
            }
        }
        let Some(initial) = set.initial else {
            println!(
                "{}",
                serde_json::json!({"set": i, "error": "no initial pose for this set"})
            );
            i += 1;
            continue;
        };
        match loc.step(&set, &from_xyyaw(initial)) {
            Ok(est) => println!("{}", serde_json::to_string(&est).context("pose to JSON")?),
            Err(e) => {
                log::error!("set {i}: {e}");
                println!(
                    "{}",
                    serde_json::json!({"set": i, "stamp_ns": set.stamp_ns, "error": e.to_string()})
                );
            }
        }
        i += 1;
    }
    Ok(())
}
