//! What one road looks like across and along: lanes, widths, median, edges, line styles and
//! its cues, all drawn from the town's random stream.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// How the two directions are separated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Median {
    /// One centre line (`centre` style).
    None,
    /// Two solid lines `width` apart (a painted median).
    Painted,
    /// Two curbs `width` apart (a raised median island).
    Raised,
}

/// The road's outer edge on each side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Edge {
    /// The lane's bound is a curb (`curbstone`, `high` or `low`).
    Curb {
        high: bool,
    },
    /// The lane's bound is a `road_border`.
    Border,
    /// A solid edge line bounds the lane; a curb (or road border) stands `shoulder_m` outside.
    LineThenCurb {
        shoulder_m: f64,
        high: bool,
    },
    LineThenBorder {
        shoulder_m: f64,
    },
}

impl Edge {
    pub fn shoulder_m(self) -> f64 {
        match self {
            Edge::LineThenCurb { shoulder_m, .. } | Edge::LineThenBorder { shoulder_m } => {
                shoulder_m
            }
            _ => 0.0,
        }
    }
}

/// A painted longitudinal line's style in the road's normal sections.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Paint {
    /// Nothing painted (worn off or never painted): a `virtual` line.
    None,
    Solid,
    /// Two parallel lines (`solid_solid`), painted as one 0.3 m band.
    Double,
    Dashed,
}

/// Everything about one road that is drawn once.
#[derive(Debug, Clone, PartialEq)]
pub struct RoadDesign {
    pub lanes_fwd: usize,
    pub lanes_bwd: usize,
    pub lane_w: f64,
    pub median: Median,
    pub median_w: f64,
    /// Centre line (with `Median::None`).
    pub centre: Paint,
    pub centre_yellow: bool,
    /// Lines between lanes of one direction.
    pub divider: Paint,
    /// Dash and gap length (0.7..9 m), along the line.
    pub dash_m: f64,
    pub gap_m: f64,
    pub edge: Edge,
    /// Solid dividers on the last metres before a junction.
    pub approach_m: Option<f64>,
    /// A stretch without any paint, as (fraction of the road where it starts, length).
    pub worn: Option<(f64, f64)>,
    /// No mid-road cues: no signs, no mid-block crossing, never dashed.
    pub plain: bool,
    /// A mid-block zebra at this fraction of the road.
    pub midblock_zebra: Option<f64>,
    /// Signs at the roadside: (fraction along, on the forward lanes' side).
    pub signs: Vec<(f64, bool)>,
}

/// Town-wide style choices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TownStyle {
    /// Yellow centre lines where the centre is solid (`color=yellow`).
    pub yellow_centres: bool,
    /// Probability that a road's dividers are missing (few markings).
    pub sparse: f64,
}

impl TownStyle {
    pub fn sample(rng: &mut ChaCha8Rng) -> TownStyle {
        TownStyle {
            yellow_centres: rng.random_bool(0.35),
            sparse: if rng.random_bool(0.2) { 0.5 } else { 0.1 },
        }
    }
}

fn lanes(rng: &mut ChaCha8Rng) -> usize {
    let x: f64 = rng.random();
    match x {
        x if x < 0.45 => 1,
        x if x < 0.75 => 2,
        x if x < 0.9 => 3,
        _ => 4,
    }
}

impl RoadDesign {
    /// Draws a road. `max_lanes` caps the lanes per direction (short or tightly curved roads).
    pub fn sample(rng: &mut ChaCha8Rng, style: &TownStyle, max_lanes: usize) -> RoadDesign {
        let max_lanes = max_lanes.clamp(1, 4);
        let lanes_fwd = lanes(rng).min(max_lanes);
        let lanes_bwd = if rng.random_bool(0.8) {
            lanes_fwd
        } else {
            (lanes_fwd + if rng.random_bool(0.5) { 1 } else { 0 })
                .saturating_sub(if rng.random_bool(0.5) { 1 } else { 0 })
                .clamp(1, max_lanes)
        };
        let lane_w = rng.random_range(2.7..=3.9);
        let wide = lanes_fwd + lanes_bwd >= 4;
        let median = match rng.random::<f64>() {
            x if x < if wide { 0.4 } else { 0.75 } => Median::None,
            x if x < 0.88 => Median::Painted,
            _ => Median::Raised,
        };
        let median_w = match median {
            Median::None => 0.0,
            Median::Painted => rng.random_range(0.6..=3.0),
            Median::Raised => rng.random_range(1.5..=6.0),
        };
        let plain = rng.random_bool(0.3);
        let single = lanes_fwd == 1 && lanes_bwd == 1;
        let centre = match rng.random::<f64>() {
            x if x < 0.1 => Paint::None,
            x if x < 0.35 && single && !plain => Paint::Dashed,
            x if x < 0.7 => Paint::Solid,
            _ => Paint::Double,
        };
        let divider = if rng.random_bool(style.sparse) {
            Paint::None
        } else if plain || rng.random_bool(0.15) {
            Paint::Solid
        } else {
            Paint::Dashed
        };
        let edge = match rng.random::<f64>() {
            x if x < 0.35 => Edge::Curb {
                high: rng.random_bool(0.7),
            },
            x if x < 0.45 => Edge::Border,
            x if x < 0.85 => Edge::LineThenCurb {
                shoulder_m: rng.random_range(0.3..=2.0),
                high: rng.random_bool(0.7),
            },
            _ => Edge::LineThenBorder {
                shoulder_m: rng.random_range(0.5..=2.5),
            },
        };
        let approach_m = rng.random_bool(0.45).then(|| rng.random_range(10.0..=30.0));
        let worn = (!plain && rng.random_bool(0.25))
            .then(|| (rng.random_range(0.25..=0.55), rng.random_range(15.0..=45.0)));
        let midblock_zebra = (!plain && rng.random_bool(0.15)).then(|| rng.random_range(0.3..=0.7));
        let mut signs = Vec::new();
        if !plain && rng.random_bool(0.6) {
            for _ in 0..rng.random_range(1..=2) {
                signs.push((rng.random_range(0.15..=0.85), rng.random_bool(0.5)));
            }
        }
        RoadDesign {
            lanes_fwd,
            lanes_bwd,
            lane_w,
            median,
            median_w,
            centre,
            centre_yellow: style.yellow_centres && centre != Paint::Dashed,
            divider,
            dash_m: rng.random_range(0.7..=9.0),
            gap_m: rng.random_range(0.7..=9.0),
            edge,
            approach_m,
            worn,
            plain,
            midblock_zebra,
            signs,
        }
    }

    /// Distance from the centreline to the outermost physical line on either side, metres.
    pub fn half_width(&self) -> f64 {
        let lanes = self.lanes_fwd.max(self.lanes_bwd) as f64;
        self.median_w / 2.0 + lanes * self.lane_w + self.edge.shoulder_m()
    }

    /// A narrower version (one lane each way, no median) for places the drawn road does not fit.
    pub fn narrowed(&self) -> RoadDesign {
        let mut d = self.clone();
        d.lanes_fwd = 1;
        d.lanes_bwd = 1;
        d.median = Median::None;
        d.median_w = 0.0;
        d
    }
}
