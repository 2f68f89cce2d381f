//! `bevloc-host record --config PROFILE --out DIR`: the profile's simulated route written as a
//! replay folder (bevloc-capture's format: raw frames as rendered, the initial pose and the
//! truth of each set), so the ECU binary can run the same frames without the simulator.

use anyhow::Context;
use bevloc_board::inputs::{BadInput, load_rig};
use bevloc_board::profile::{SourceProfile, load_profile};
use bevloc_capture::{FrameSet, FrameSource, ReplayWriter};

use crate::cli::RecordArgs;
use crate::sim::{load_sim_world, route};

pub fn run(args: &RecordArgs) -> anyhow::Result<()> {
    let p = load_profile(&args.config)?;
    let SourceProfile::Sim {
        frames,
        seed,
        rate_hz,
    } = p.source
    else {
        return Err(BadInput(format!(
            "{}: source.kind must be \"sim\" to record (a replay or V4L2 source is recorded already or live)",
            args.config.display()
        ))
        .into());
    };
    if args.out.exists()
        && std::fs::read_dir(&args.out)
            .with_context(|| format!("cannot read {}", args.out.display()))?
            .next()
            .is_some()
    {
        return Err(BadInput(format!(
            "--out {}: the folder is not empty (a recording never overwrites one)",
            args.out.display()
        ))
        .into());
    }
    let map = load_sim_world(&p.map)?;
    let (rig, _) = load_rig(Some(&p.rig))?;
    let mut source = route(&map, &rig, frames, seed, rate_hz)?;
    let mut writer = ReplayWriter::create(&args.out, source.streams())?;
    let mut set = FrameSet::new(source.streams())?;
    let mut n = 0usize;
    while source.next_set(&mut set)? {
        writer.push(&set)?;
        n += 1;
    }
    let index = writer.finish()?;
    log::info!("recorded {n} sets of {} cameras", source.streams().len());
    println!("{}", index.display());
    Ok(())
}
