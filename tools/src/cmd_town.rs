//! `bevloc-host town`: write a procedural town as a Lanelet2 map, or check a range of seeds.

use std::ops::Range;

use anyhow::Context;
use bevloc_sim::town::{TownOptions, check_seeds, generate_town};

use crate::cli::TownArgs;
use bevloc_board::inputs::BadInput;

/// Writes the town of `--seed` to `--out` and prints its summary (JSON with `--json`), or with
/// `--check-seeds A..B` generates every seed (each checked through the loader), prints one JSON
/// line of counts and fails unless all are valid and distinct.
pub fn run(args: &TownArgs) -> anyhow::Result<()> {
    let opts = TownOptions {
        size_m: args.size,
        left_hand: None,
        cues: args.cues,
    };
    if !(args.size.is_finite() && (100.0..=1000.0).contains(&args.size)) {
        return Err(BadInput(format!("--size {} is outside 100..=1000 m", args.size)).into());
    }
    if let Some(range) = &args.check_seeds {
        let seeds = parse_range(range)?;
        let check = check_seeds(seeds.clone(), &opts);
        println!("{}", serde_json::to_string(&check)?);
        if !check.failures.is_empty() {
            anyhow::bail!(
                "{} of {} seeds gave no valid town: {}",
                check.failures.len(),
                check.seeds,
                check.failures.join("; ")
            );
        }
        if check.distinct != check.valid {
            anyhow::bail!(
                "only {} distinct texts among {} towns",
                check.distinct,
                check.valid
            );
        }
        return Ok(());
    }
    let Some(out) = &args.out else {
        return Err(BadInput("--out FILE is required (or --check-seeds A..B)".into()).into());
    };
    let town = generate_town(args.seed, &opts)?; // TownError says its kind (exit code).
    town.write(out).context("cannot write the town")?;
    let s = &town.summary;
    if args.json {
        println!("{}", serde_json::to_string(s)?);
    } else {
        println!(
            "town seed {}: {} ({}-hand), {} junctions, {} roads, {:.2} km of lanes, {} stop lines, {} crossings, {} poles, {} mapped dashes -> {}",
            s.seed,
            s.region,
            if s.left_hand_traffic { "left" } else { "right" },
            s.junctions,
            s.roads,
            s.lanes_km,
            s.stop_lines,
            s.zebra_crossings + s.plain_crossings,
            s.traffic_lights + s.traffic_signs,
            s.dashes,
            out.display()
        );
    }
    Ok(())
}

/// `A..B` (B excluded) with A < B.
fn parse_range(text: &str) -> anyhow::Result<Range<u64>> {
    let bad = || {
        BadInput(format!(
            "--check-seeds '{text}' is not A..B with whole numbers A < B"
        ))
    };
    let (a, b) = text.split_once("..").ok_or_else(bad)?;
    let a: u64 = a.trim().parse().map_err(|_| bad())?;
    let b: u64 = b.trim().parse().map_err(|_| bad())?;
    if a >= b {
        return Err(bad().into());
    }
    Ok(a..b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges() {
        assert_eq!(parse_range("0..1000").unwrap(), 0..1000);
        assert_eq!(parse_range(" 5 .. 7").unwrap(), 5..7);
        for bad in ["", "3", "5..5", "7..5", "a..b", "-1..3", "1...3"] {
            assert!(parse_range(bad).is_err(), "{bad}");
        }
    }
}
