//! `bevloc-host oracle`: the ceiling the data allows, and the split statistics, for real maps or
//! procedural towns (see `bevloc_sim::oracle`).

use std::time::Instant;

use anyhow::Context;
use bevloc_map::HdMap;
use bevloc_sim::dataset::model_camera;
use bevloc_sim::oracle::{
    MapSurvey, Oracle, OracleSearch, OracleTolerance, SplitReport, Visibility,
};
use bevloc_sim::places::TownSplit;
use bevloc_sim::{Split, TownOptions, generate_town, sim_world};

use crate::cli::OracleArgs;
use bevloc_board::inputs::{BadInput, load_map, load_rig};

/// Surveys the places, prints the report as one JSON object and a markdown row.
pub fn run(args: &OracleArgs) -> anyhow::Result<()> {
    let (rig, _) = load_rig(args.rig.rig.as_deref())?;
    let spec = bevloc_preprocess::PreprocessSpec::EDGE_1600X900;
    let cams = rig.cameras.iter().map(|c| model_camera(c, &spec)).collect();
    let oracle = Oracle::new(&Visibility::new(cams), OracleSearch::PAPER);
    let started = Instant::now();
    let places = places(args)?;
    if places.is_empty() {
        return Err(BadInput("give --map PATH (repeatable) or --towns train|val".into()).into());
    }
    let mut surveys: Vec<MapSurvey> = Vec::with_capacity(places.len());
    for (i, map) in places.iter().enumerate() {
        let world = sim_world(map);
        let survey = bevloc_sim::oracle::survey_map(
            &world,
            &oracle,
            Split::All,
            args.poses,
            args.seed.wrapping_add(i as u64),
        )
        .with_context(|| format!("survey of {}", map.name))?;
        log::debug!(
            "{} ({}/{}): {:.2} km of lanes, {} poses",
            map.name,
            i + 1,
            places.len(),
            survey.lanes_km,
            survey.records.len()
        );
        surveys.push(survey);
    }
    let name = args.name.clone().unwrap_or_else(|| match args.towns {
        Some(t) => format!("towns-{}", t.key()),
        None => places
            .iter()
            .map(|m| m.name.as_str())
            .collect::<Vec<_>>()
            .join("+"),
    });
    let report = SplitReport::tally(&name, &surveys, OracleTolerance::TARGETS);
    let secs = started.elapsed().as_secs_f64();
    log::info!(
        "{} poses in {secs:.1} s ({:.0} ms per pose)",
        report.poses,
        1e3 * secs / report.poses.max(1) as f64
    );
    let json = serde_json::to_string_pretty(&report)?;
    if let Some(path) = &args.json {
        std::fs::write(path, &json).with_context(|| format!("cannot write {}", path.display()))?;
    }
    println!("{json}");
    println!("{}", markdown_row(&report));
    Ok(())
}

/// The maps to survey: the `--map` files, or `--places` towns of a split.
fn places(args: &OracleArgs) -> anyhow::Result<Vec<HdMap>> {
    let mut maps = Vec::new();
    for path in &args.map {
        maps.push(load_map(path)?);
    }
    if let Some(split) = args.towns {
        let split: TownSplit = split.into();
        for k in 0..args.places as u64 {
            let seed = split.seed(k);
            let town = generate_town(seed, &TownOptions::default())?;
            let map = town
                .load(&format!("town-{seed}"))
                .with_context(|| format!("town seed {seed} does not load"))?;
            maps.push(map);
        }
    }
    Ok(maps)
}

fn pct(v: f64) -> String {
    format!("{:.1} %", 100.0 * v)
}

/// `| split | places | km | poses | cues in view (stop, crossing, pole, dash end, any) |
/// oracle lat / lon / yaw / all | lon with a cue / without |`.
fn markdown_row(r: &SplitReport) -> String {
    let c = |k: &str| pct(r.cue_share.get(k).copied().unwrap_or(0.0));
    let lon = |k: &str| {
        r.oracle_by_cue.get(k).map_or("-".to_string(), |w| {
            format!("{} of {}", pct(w.longitudinal), w.poses)
        })
    };
    format!(
        "| {} | {} | {:.2} | {} | {} / {} / {} / {} / {} | {} / {} / {} / {} | {} | {} |",
        r.split,
        r.places,
        r.lanes_km,
        r.poses,
        c("stop_line"),
        c("crossing"),
        c("pole"),
        c("dash_end"),
        c("any"),
        pct(r.oracle.lateral),
        pct(r.oracle.longitudinal),
        pct(r.oracle.yaw),
        pct(r.oracle.all),
        lon("dash_end"),
        lon("none"),
    )
}
