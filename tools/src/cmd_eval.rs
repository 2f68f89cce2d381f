//! `bevloc-host eval`: accuracy and latency of one or more bundles on the same simulated frames.

use std::path::{Path, PathBuf};

use anyhow::Context;
use bevloc_capture::{FrameSet, FrameSource};
use bevloc_runtime::{Pose2, PoseEstimate, Status, error_in_vehicle, relative};
use bevloc_sim::Perturbation;
use bevloc_sim::{SimFrameOptions, SimFrameSource, SimPath};
use serde_json::json;

use crate::cli::{EvalArgs, SHIPPED_MODELS};
use bevloc_board::clock::SystemClock;
use bevloc_board::inputs::load_rig;
use bevloc_board::pipeline::{Fault, Pipeline, PoseSink};
use bevloc_board::pose_in::InitialPoses;

use crate::sim::load_sim_world;
use bevloc_board::session::{axes, localizer, mae, open_bundle, quantile, tree_path};

/// Per model: errors (lon m, lat m, yaw rad) and step latency.
struct Track {
    name: String,
    errs: Vec<[f64; 3]>,
    latency_ms: Vec<f64>,
    status: [usize; 3],
    /// Per set: whether the map constrained it (not `Status::Unconstrained`: the initial pose
    /// passed through because no map element was in range).
    constrained: Vec<bool>,
    coverage: Coverage,
}

/// How well the network's per-frame sigma covers its errors: per axis, the frames whose
/// |error| is at most one sigma. The error is `delta` against the true `init_from_true`, axis
/// by axis in the initial vehicle frame, the frame the sigma is given in (not the true
/// vehicle frame of the MAE columns). A calibrated sigma covers about 0.683 of the frames.
#[derive(Debug, Default)]
struct Coverage {
    /// Frames whose estimate carried a sigma.
    frames: usize,
    /// Of those, per axis (x m, y m, yaw rad): |error| <= sigma.
    within: [usize; 3],
}

impl Coverage {
    fn add(&mut self, delta: [f64; 3], true_delta: [f64; 3], sigma: [f64; 3]) {
        use std::f64::consts::{PI, TAU};
        self.frames += 1;
        for k in 0..3 {
            let mut e = delta[k] - true_delta[k];
            if k == 2 {
                // Both yaws are in (-pi, pi]: their difference is wrapped back into it.
                e = (e + PI).rem_euclid(TAU) - PI;
            }
            if e.abs() <= sigma[k] {
                self.within[k] += 1;
            }
        }
    }

    /// The fractions per axis; `None` when no estimate carried a sigma (a bundle whose head
    /// has no sigma output), so such a model's report is unchanged.
    fn json(&self) -> Option<serde_json::Value> {
        (self.frames > 0).then(|| {
            let f = |k: usize| self.within[k] as f64 / self.frames as f64;
            json!({"longitudinal": f(0), "lateral": f(1), "yaw": f(2), "frames": self.frames})
        })
    }
}

/// Eval's sink: every model's errors, latency, status and sigma coverage on the same sets.
/// A set that cannot be localized ends the evaluation.
struct EvalSink<'a> {
    /// One per localizer, in the pipeline's order.
    tracks: Vec<Track>,
    /// The initial pose's errors, per set.
    initial_errs: Vec<[f64; 3]>,
    bar: &'a indicatif::ProgressBar,
}

impl PoseSink for EvalSink<'_> {
    fn pose(
        &mut self,
        index: u64,
        set: &FrameSet,
        init: Pose2,
        estimates: &[PoseEstimate],
    ) -> anyhow::Result<()> {
        let Some(truth) = set.truth else {
            anyhow::bail!("simulated set {index} has no true pose");
        };
        self.initial_errs.push(error_in_vehicle(init, truth));
        // What the network should have found: `init_from_true`, the frame of its sigma.
        let true_delta = relative(init, truth);
        for (est, t) in estimates.iter().zip(&mut self.tracks) {
            t.errs.push(error_in_vehicle(est.world_from_vehicle, truth));
            t.latency_ms.push(est.latency.total_ms);
            if let Some(sigma) = est.sigma {
                t.coverage.add(est.delta, true_delta, sigma);
            }
            t.constrained.push(est.status != Status::Unconstrained);
            t.status[match est.status {
                Status::Ok => 0,
                Status::Degraded => 1,
                Status::Unconstrained => 2,
            }] += 1;
        }
        self.bar.inc(1);
        Ok(())
    }

    fn fault(&mut self, index: u64, _set: &FrameSet, fault: Fault) -> anyhow::Result<()> {
        Err(fault.into_error(format!("frame {index}")))
    }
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
    let mut source = SimFrameSource::new(
        &map,
        &rig,
        SimFrameOptions {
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
            constrained: Vec::new(),
            coverage: Coverage::default(),
        });
        locs.push(localizer(&b, &rig, &map, source.streams(), args.threads)?);
    }
    let bar = indicatif::ProgressBar::new(source.len() as u64);
    let mut eval = EvalSink {
        tracks,
        initial_errs: Vec::new(),
        bar: &bar,
    };
    let clock = SystemClock::new();
    let end =
        Pipeline::new(&mut locs, &clock).run(&mut source, &mut InitialPoses::Source, &mut eval)?;
    let i = end.sets;
    let EvalSink {
        tracks,
        initial_errs,
        ..
    } = eval;
    bar.finish_and_clear();
    let (init_mae, init_p90) = summary(&initial_errs);
    println!(
        "bevloc-host eval: {} frames on {}, seed {}, {} thread(s)\n",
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
        let mut model = json!({
            "variant": t.name, "mae": m, "p90": p,
            "latency_ms": {"p50": l50, "p99": l99},
            "status": {"ok": t.status[0], "degraded": t.status[1], "unconstrained": t.status[2]},
        });
        if let Some(c) = t.coverage.json() {
            model["sigma_coverage"] = c;
        }
        model["constrained"] = constrained_summary(&t.constrained, &t.errs, &initial_errs);
        models.push(model);
    }
    // The frames the map constrained: a frame with no map element in range passes the initial
    // pose through (no model can refine it), so the rows above carry its initial error.
    println!(
        "\n| the constrained frames only | lateral MAE (m) | lateral p90 (m) | longitudinal MAE (m) | longitudinal p90 (m) | yaw MAE (deg) | yaw p90 (deg) | | |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (t, m) in tracks.iter().zip(&models) {
        let c = &m["constrained"];
        let n = &c["frames"];
        row(
            &format!("initial, {n} frames"),
            &c["initial_mae"],
            &c["initial_p90"],
            None,
        );
        row(
            &format!("{}, {n} frames", t.name),
            &c["mae"],
            &c["p90"],
            None,
        );
    }
    // Only for models whose head gives a sigma: the report of the others is as it was.
    let covered: Vec<_> = tracks
        .iter()
        .filter_map(|t| Some((&t.name, t.coverage.json()?)))
        .collect();
    if !covered.is_empty() {
        println!(
            "\n| one-sigma coverage (0.683: calibrated) | longitudinal | lateral | yaw | frames |"
        );
        println!("|---|---|---|---|---|");
        for (name, c) in &covered {
            let f = |k: &str| c[k].as_f64().unwrap_or(f64::NAN);
            println!(
                "| {name} | {:.3} | {:.3} | {:.3} | {} |",
                f("longitudinal"),
                f("lateral"),
                f("yaw"),
                c["frames"]
            );
        }
    }
    if let Some(path) = &args.json {
        let first = &models[0];
        let mut out = json!({
            "frames": i, "seed": args.seed, "map": map.name, "threads": args.threads,
            "command": std::env::args().collect::<Vec<_>>().join(" "),
            "cpu": bevloc_board::machine::cpu_summary(),
            "mae": first["mae"], "p90": first["p90"], "latency_ms": first["latency_ms"],
            "variant": first["variant"],
            "initial_mae": init_mae, "initial_p90": init_p90,
            "models": models,
        });
        if let Some(c) = first.get("sigma_coverage") {
            out["sigma_coverage"] = c.clone();
        }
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

/// The errors of the frames a model's map constrained, and the initial pose's on the same
/// frames: `{"frames", "mae", "p90", "initial_mae", "initial_p90"}`.
fn constrained_summary(
    constrained: &[bool],
    errs: &[[f64; 3]],
    initial: &[[f64; 3]],
) -> serde_json::Value {
    let pick = |all: &[[f64; 3]]| -> Vec<[f64; 3]> {
        all.iter()
            .zip(constrained)
            .filter(|(_, c)| **c)
            .map(|(e, _)| *e)
            .collect()
    };
    let (kept, kept_init) = (pick(errs), pick(initial));
    let (m, p) = summary(&kept);
    let (im, ip) = summary(&kept_init);
    json!({"frames": kept.len(), "mae": m, "p90": p, "initial_mae": im, "initial_p90": ip})
}

/// One curve of the CDF plot: its name, colour and errors (lon m, lat m, yaw rad).
type Curve<'a> = (&'a str, [u8; 3], Vec<[f64; 3]>);

/// The CDF plot's size in pixels: three panels side by side under a title line.
const CDF_SIZE: (u32, u32) = (1500, 480);

/// The plot is drawn at this multiple of `CDF_SIZE` and scaled down: plotters' ab_glyph text
/// places each glyph to a whole pixel (periods rose by a pixel at 13 px), and lines get
/// smooth edges.
const CDF_SUPERSAMPLE: u32 = 2;

/// DejaVu Sans (board/assets/fonts/LICENSE_DEJAVU), embedded: plotters' ab_glyph text
/// renders a registered font, so the plot needs no system font library.
const CDF_FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

fn register_cdf_font() -> anyhow::Result<()> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, CDF_FONT)
            .is_ok()
    });
    anyhow::ensure!(ok, "the embedded plot font does not parse");
    Ok(())
}

/// Points of the empirical CDF of `v` (sorted, >= 0) as a step line from 0 to `lim`: the
/// fraction of frames with |error| ≤ x.
fn cdf_steps(v: &[f64], lim: f64) -> Vec<(f64, f64)> {
    let n = v.len().max(1) as f64;
    let mut pts = vec![(0.0, 0.0)];
    for (i, &e) in v.iter().enumerate() {
        if e > lim {
            pts.push((lim, i as f64 / n));
            return pts;
        }
        pts.push((e, i as f64 / n));
        pts.push((e, (i + 1) as f64 / n));
    }
    pts.push((lim, v.len() as f64 / n));
    pts
}

/// Three panels (longitudinal 0-3 m, lateral 0-1.5 m, yaw 0-3 deg), each the fraction of
/// frames (y, 0-1) with |error| at most x, drawn with plotters: axes with units, ticks, a
/// title per panel and a legend naming each curve with its MAE and p90, which are also marked
/// on the curve (dot: MAE, triangle: p90). Colours as given (eval: grey initial, then blue,
/// orange, green for the models in order).
fn cdf_png(path: &Path, curves: &[Curve<'_>]) -> anyhow::Result<()> {
    use plotters::prelude::*;
    register_cdf_font()?;
    let s = CDF_SUPERSAMPLE;
    let (si, sf) = (s as i32, f64::from(s));
    let (w, h) = (CDF_SIZE.0 * s, CDF_SIZE.1 * s);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let draw_err =
            |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("cannot draw the CDF plot: {e}");
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let frames = curves.first().map_or(0, |c| c.2.len());
        let root = root
            .margin(8 * s, 0, 0, 0)
            .titled(
                &format!("Error CDF over {frames} frames: fraction of frames with |error| ≤ x"),
                ("sans-serif", 20.0 * sf),
            )
            .map_err(draw_err)?
            .margin(4 * s, 0, 0, 0);
        let panels = [
            ("longitudinal error", "|longitudinal error| (m)", "m", 3.0),
            ("lateral error", "|lateral error| (m)", "m", 1.5),
            ("yaw error", "|yaw error| (deg)", "deg", 3.0),
        ];
        for (k, (area, (title, x_desc, unit, lim))) in
            root.split_evenly((1, 3)).iter().zip(panels).enumerate()
        {
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 17.0 * sf))
                .margin(12 * s)
                .x_label_area_size(42 * s)
                .y_label_area_size(52 * s)
                .build_cartesian_2d(0f64..lim, 0f64..1f64)
                .map_err(draw_err)?;
            chart
                .configure_mesh()
                .x_desc(x_desc)
                .y_desc("fraction of frames")
                .x_labels(7)
                .y_labels(6)
                .max_light_lines(4)
                .x_label_formatter(&|v| format!("{v:.1}"))
                .y_label_formatter(&|v| format!("{v:.1}"))
                .label_style(("sans-serif", 13.0 * sf))
                .axis_desc_style(("sans-serif", 14.0 * sf))
                .light_line_style(RGBColor(238, 238, 238).stroke_width(s))
                .bold_line_style(RGBColor(215, 215, 215).stroke_width(s))
                .axis_style(BLACK.stroke_width(s))
                .draw()
                .map_err(draw_err)?;
            for (name, [r, g, b], errs) in curves {
                let color = RGBColor(*r, *g, *b);
                let mut v: Vec<f64> = errs
                    .iter()
                    .map(|e| if k == 2 { e[k].to_degrees() } else { e[k] }.abs())
                    .collect();
                v.sort_by(f64::total_cmp);
                let (m, p90) = (mae(&v), quantile(&v, 0.9));
                let frac = |x: f64| v.partition_point(|&e| e <= x) as f64 / v.len().max(1) as f64;
                chart
                    .draw_series(LineSeries::new(
                        cdf_steps(&v, lim),
                        color.stroke_width(2 * s),
                    ))
                    .map_err(draw_err)?
                    .label(format!("{name} (MAE {m:.2} {unit}, p90 {p90:.2} {unit})"))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 22 * si, y)], color.stroke_width(3 * s))
                    });
                if m <= lim {
                    chart
                        .draw_series([Circle::new((m, frac(m)), 5 * si, color.filled())])
                        .map_err(draw_err)?;
                }
                if p90 <= lim {
                    chart
                        .draw_series([TriangleMarker::new((p90, 0.9), 6 * si, color.filled())])
                        .map_err(draw_err)?;
                }
            }
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                .map_err(draw_err)?
                .label("\u{25cf} MAE   \u{25b2} p90")
                .legend(|(x, y)| EmptyElement::at((x, y)));
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .legend_area_size(30 * s)
                .label_font(("sans-serif", 13.0 * sf))
                .background_style(WHITE.mix(0.9))
                .border_style(RGBColor(190, 190, 190).stroke_width(s))
                .margin(8 * si)
                .draw()
                .map_err(draw_err)?;
        }
        root.present().map_err(draw_err)?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).context("CDF plot buffer size")?;
    let (w, h) = CDF_SIZE;
    image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle)
        .save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_constrained_summary_keeps_only_the_constrained_frames() {
        let errs = [[1.0, 0.1, 0.0], [9.0, 9.0, 9.0], [3.0, 0.3, 0.0]];
        let initial = [[2.0, 0.2, 0.0], [9.0, 9.0, 9.0], [4.0, 0.4, 0.0]];
        let s = constrained_summary(&[true, false, true], &errs, &initial);
        assert_eq!(s["frames"], 2);
        let near = |v: &serde_json::Value, want: f64| (v.as_f64().unwrap() - want).abs() < 1e-12;
        assert!(near(&s["mae"]["longitudinal_m"], 2.0));
        assert!(near(&s["mae"]["lateral_m"], 0.2));
        assert!(near(&s["initial_mae"]["longitudinal_m"], 3.0));
        assert!(near(&s["p90"]["longitudinal_m"], 3.0));
        let none = constrained_summary(&[false, false, false], &errs, &initial);
        assert_eq!(none["frames"], 0);
        assert!(none["mae"]["lateral_m"].is_null() || near(&none["mae"]["lateral_m"], 0.0));
    }

    #[test]
    fn cdf_png_draws_three_panels_with_curves_and_legends() {
        // Two synthetic curves: an initial pose spread over the axes' ranges and a model
        // with a third of its errors, alternating signs (the plot takes |error|).
        let n = 60;
        let initial: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let f = (i as f64 + 0.5) / n as f64 * if i % 2 == 0 { 1.0 } else { -1.0 };
                [2.0 * f, 1.0 * f, (2.0 * f).to_radians()]
            })
            .collect();
        let model: Vec<[f64; 3]> = initial.iter().map(|e| e.map(|x| x / 3.0)).collect();
        let (grey, blue) = ([150u8, 150, 150], [40u8, 120, 255]);
        let curves = vec![("initial", grey, initial), ("f32", blue, model)];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("e.cdf.png");
        cdf_png(&path, &curves).unwrap();

        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), CDF_SIZE);
        let (w, h) = CDF_SIZE;
        let pw = w / 3;
        let count = |x0: u32, x1: u32, y0: u32, y1: u32, f: &dyn Fn(&image::Rgb<u8>) -> bool| {
            (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .filter(|&(x, y)| f(img.get_pixel(x, y)))
                .count()
        };
        for k in 0..3 {
            let (x0, x1) = (k * pw, (k + 1) * pw);
            let non_white = count(x0, x1, 0, h, &|p| p.0 != [255; 3]);
            assert!(non_white > 5000, "panel {k}: {non_white} non-white pixels");
            let mut colours: Vec<[u8; 3]> = (0..h)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .map(|(x, y)| img.get_pixel(x, y).0)
                .collect();
            colours.sort_unstable();
            colours.dedup();
            assert!(colours.len() > 30, "panel {k}: {} colours", colours.len());
            for c in [grey, blue] {
                let on_curve = count(x0, x1, 0, h, &|p| p.0 == c);
                assert!(on_curve > 150, "panel {k}: {on_curve} pixels of {c:?}");
            }
            // The legend sits in the plot's lower right, where no curve passes: its text is
            // the only dark ink there (the axes lie further left and lower, the grid is light).
            let legend = count(x0 + pw / 2, x1 - 14, h / 2, h - 62, &|p| {
                p.0.iter().all(|&v| v < 110)
            });
            assert!(legend > 400, "panel {k}: {legend} dark legend pixels");
        }
    }

    #[test]
    fn coverage_counts_errors_within_one_sigma_per_axis() {
        let mut c = Coverage::default();
        assert_eq!(c.json(), None, "no sigma, no coverage");
        let sigma = [0.5, 0.2, 0.1];
        // Within on x and yaw, outside on y.
        c.add([1.0, 0.0, 0.0], [1.4, 0.3, 0.005], sigma);
        // Outside on x; y exactly at one sigma counts as within; yaw across +-pi is close.
        c.add([0.0, 0.2, 3.1], [0.6, 0.0, -3.1], sigma);
        let v = c.json().unwrap();
        assert_eq!(v["frames"], 2);
        assert_eq!(v["longitudinal"], 0.5);
        assert_eq!(v["lateral"], 0.5);
        assert_eq!(v["yaw"], 1.0);
    }
}
