//! `bevloc eval`: accuracy and latency of one or more bundles on the same simulated frames.

use std::path::{Path, PathBuf};

use anyhow::Context;
use bevloc_capture::{FrameSet, FrameSource};
use bevloc_runtime::{SimOptions, SimPath, SimSource, Status, error_in_vehicle, from_xyyaw};
use bevloc_sim::Perturbation;
use serde_json::json;

use crate::cli::{EvalArgs, SHIPPED_MODELS};
use crate::inputs::{load_rig, load_sim_world};
use crate::session::{axes, localizer, mae, open_bundle, quantile, tree_path};

/// Per model: errors (lon m, lat m, yaw rad) and step latency.
struct Track {
    name: String,
    errs: Vec<[f64; 3]>,
    latency_ms: Vec<f64>,
    status: [usize; 3],
}

fn summary(errs: &[[f64; 3]]) -> (serde_json::Value, serde_json::Value) {
    let [lon, lat, yaw] = axes(errs);
    let abs = |v: &[f64]| v.iter().map(|x| x.abs()).collect::<Vec<_>>();
    (
        json!({"lateral_m": mae(&lat), "longitudinal_m": mae(&lon), "yaw_deg": mae(&yaw)}),
        json!({"lateral_m": quantile(&abs(&lat), 0.9), "longitudinal_m": quantile(&abs(&lon), 0.9),
               "yaw_deg": quantile(&abs(&yaw), 0.9)}),
    )
}

pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let map = load_sim_world(&args.map.map)?;
    let (rig, _) = load_rig(args.rig.rig.as_deref())?;
    let dirs: Vec<PathBuf> = if args.model.is_empty() {
        SHIPPED_MODELS.iter().map(|m| tree_path(m)).collect()
    } else {
        args.model.clone()
    };
    let mut source = SimSource::new(
        &map,
        &rig,
        SimOptions {
            seed: args.seed,
            path: SimPath::Random {
                frames: args.frames,
            },
            perturbation: Perturbation::PAPER,
            period_ns: 100_000_000,
        },
    )
    .context("cannot set up the simulated poses")?;
    let mut locs = Vec::new();
    let mut tracks = Vec::new();
    for d in &dirs {
        let b = open_bundle(d)?;
        tracks.push(Track {
            name: b.manifest.variant.clone(),
            errs: Vec::new(),
            latency_ms: Vec::new(),
            status: [0; 3],
        });
        locs.push(localizer(&b, &rig, &map, source.streams(), args.threads)?);
    }
    let mut initial_errs = Vec::new();
    let mut set = FrameSet::new(source.streams())?;
    let bar = indicatif::ProgressBar::new(source.len() as u64);
    let mut i = 0;
    while source.next_set(&mut set)? {
        let (Some(init), Some(truth)) = (set.initial, set.truth) else {
            anyhow::bail!("simulated set {i} has no initial or true pose");
        };
        let (init, truth) = (from_xyyaw(init), from_xyyaw(truth));
        initial_errs.push(error_in_vehicle(&init, &truth));
        for (loc, t) in locs.iter_mut().zip(&mut tracks) {
            let est = loc
                .step(&set, &init)
                .with_context(|| format!("frame {i}"))?;
            t.errs.push(error_in_vehicle(
                &from_xyyaw([est.x, est.y, est.yaw]),
                &truth,
            ));
            t.latency_ms.push(est.latency.total_ms);
            t.status[match est.status {
                Status::Ok => 0,
                Status::Degraded => 1,
                Status::Unconstrained => 2,
            }] += 1;
        }
        bar.inc(1);
        i += 1;
    }
    bar.finish_and_clear();
    let (init_mae, init_p90) = summary(&initial_errs);
    println!(
        "bevloc eval: {} frames on {}, seed {}, {} thread(s)\n",
        i, map.name, args.seed, args.threads
    );
    println!(
        "| | lateral MAE (m) | lateral p90 (m) | longitudinal MAE (m) | longitudinal p90 (m) | yaw MAE (deg) | yaw p90 (deg) | latency p50 (ms) | latency p99 (ms) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let row = |name: &str, m: &serde_json::Value, p: &serde_json::Value, l: Option<(f64, f64)>| {
        let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
        let (l50, l99) = l.map_or(("".to_string(), "".to_string()), |(a, b)| {
            (format!("{a:.1}"), format!("{b:.1}"))
        });
        println!(
            "| {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {l50} | {l99} |",
            f(m, "lateral_m"),
            f(p, "lateral_m"),
            f(m, "longitudinal_m"),
            f(p, "longitudinal_m"),
            f(m, "yaw_deg"),
            f(p, "yaw_deg")
        );
    };
    row("initial (unrefined)", &init_mae, &init_p90, None);
    let mut models = Vec::new();
    for t in &tracks {
        let (m, p) = summary(&t.errs);
        let (l50, l99) = (quantile(&t.latency_ms, 0.5), quantile(&t.latency_ms, 0.99));
        row(&t.name, &m, &p, Some((l50, l99)));
        models.push(json!({
            "variant": t.name, "mae": m, "p90": p,
            "latency_ms": {"p50": l50, "p99": l99},
            "status": {"ok": t.status[0], "degraded": t.status[1], "unconstrained": t.status[2]},
        }));
    }
    if let Some(path) = &args.json {
        let first = &models[0];
        let out = json!({
            "frames": i, "seed": args.seed, "map": map.name, "threads": args.threads,
            "command": std::env::args().collect::<Vec<_>>().join(" "),
            "mae": first["mae"], "p90": first["p90"], "latency_ms": first["latency_ms"],
            "variant": first["variant"],
            "initial_mae": init_mae, "initial_p90": init_p90,
            "models": models,
        });
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        std::fs::write(path, serde_json::to_string_pretty(&out)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        let png = path.with_extension("cdf.png");
        let mut curves = vec![("initial", [150u8, 150, 150], initial_errs.clone())];
        let colors = [[40u8, 120, 255], [255, 120, 40], [40, 200, 80]];
        for (t, c) in tracks.iter().zip(colors.iter().cycle()) {
            curves.push((t.name.as_str(), *c, t.errs.clone()));
        }
        cdf_png(&png, &curves)?;
        println!("\nwrote {} and {}", path.display(), png.display());
    }
    Ok(())
}

/// One curve of the CDF plot: its name, colour and errors (lon m, lat m, yaw rad).
type Curve<'a> = (&'a str, [u8; 3], Vec<[f64; 3]>);

/// Three panels (longitudinal 0-3 m, lateral 0-1.5 m, yaw 0-3 deg), each the fraction of
/// frames (y, 0-1) with |error| below x; one colour per curve (legend in the eval output:
/// grey initial, then blue, orange, green for the models in order).
fn cdf_png(path: &Path, curves: &[Curve<'_>]) -> anyhow::Result<()> {
    let (pw, ph, pad) = (400u32, 300u32, 20u32);
    let (w, h) = (3 * pw, ph);
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let limits = [3.0, 1.5, 3.0];
    for (k, lim) in limits.iter().enumerate() {
        let x0 = k as u32 * pw + pad;
        let (iw, ih) = (pw - 2 * pad, ph - 2 * pad);
        for x in x0..x0 + iw {
            img.put_pixel(x, pad + ih, image::Rgb([0, 0, 0]));
        }
        for y in pad..pad + ih {
            img.put_pixel(x0, y, image::Rgb([0, 0, 0]));
        }
        for (_, color, errs) in curves {
            let mut v: Vec<f64> = errs
                .iter()
                .map(|e| {
                    if k == 2 {
                        e[k].to_degrees().abs()
                    } else {
                        e[k].abs()
                    }
                })
                .collect();
            v.sort_by(f64::total_cmp);
            for px in 0..iw {
                let xv = lim * f64::from(px) / f64::from(iw);
                let frac = v.partition_point(|&e| e <= xv) as f64 / v.len().max(1) as f64;
                let py = pad + ih - (frac * f64::from(ih)).round() as u32;
                for dy in 0..2 {
                    let y = (py + dy).min(h - 1);
                    img.put_pixel(x0 + px, y, image::Rgb(*color));
                }
            }
        }
    }
    img.save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}
