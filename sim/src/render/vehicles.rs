//! Other vehicles: boxes placed on road lanelets near the ego vehicle, as occluders.
//!
//! Placement depends only on the look's seed, the scene and the ego pose, so every camera of
//! a sample sees the same vehicles.

use nalgebra::Isometry2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::look::Look;
use crate::scene::vertical::{Material, Shape, Vertical};
use crate::scene::{PixelClass, Scene, hash64};

/// Vehicles stand between these distances from the ego vehicle's centre.
const MIN_RANGE_M: f32 = 7.0;
const MAX_RANGE_M: f32 = 45.0;
/// Minimum spacing of two vehicle centres.
const MIN_SPACING_M: f32 = 6.5;
/// The ego vehicle's centre lies this far ahead of its rear axle.
const EGO_CENTRE_AHEAD_M: f32 = 1.4;
/// Body colours (display RGB).
pub(crate) const PALETTE: [[f32; 3]; 8] = [
    [0.85, 0.85, 0.86],
    [0.12, 0.12, 0.13],
    [0.55, 0.56, 0.58],
    [0.62, 0.10, 0.10],
    [0.12, 0.22, 0.50],
    [0.80, 0.80, 0.78],
    [0.30, 0.32, 0.30],
    [0.75, 0.62, 0.20],
];

/// A placed vehicle: its box, and the data its shadow needs.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PlacedVehicle {
    pub body: Vertical,
}

/// Places `look.vehicles` vehicles (fewer if the road near the ego has no room).
pub(crate) fn place(
    scene: &Scene,
    look: &Look,
    world_from_vehicle: &Isometry2<f64>,
) -> Vec<PlacedVehicle> {
    let mut out = Vec::new();
    if look.vehicles == 0 {
        return out;
    }
    let origin = scene.origin();
    let yaw = world_from_vehicle.rotation.angle();
    let ego = [
        (world_from_vehicle.translation.x + yaw.cos() * EGO_CENTRE_AHEAD_M as f64 - origin[0])
            as f32,
        (world_from_vehicle.translation.y + yaw.sin() * EGO_CENTRE_AHEAD_M as f64 - origin[1])
            as f32,
    ];
    let near: Vec<_> = scene
        .lanes()
        .iter()
        .filter(|l| {
            l.min[0] < ego[0] + MAX_RANGE_M
                && l.max[0] > ego[0] - MAX_RANGE_M
                && l.min[1] < ego[1] + MAX_RANGE_M
                && l.max[1] > ego[1] - MAX_RANGE_M
        })
        .collect();
    if near.is_empty() {
        return out;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(hash64(look.seed ^ 0x0CC1_D0D5));
    let dist = |a: [f32; 2], b: [f32; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    for _ in 0..look.vehicles {
        for _attempt in 0..8 {
            let lane = near[rng.random_range(0..near.len())];
            let n = lane.points.len();
            let i = rng.random_range(0..n - 1);
            let (a, b) = (lane.points[i], lane.points[i + 1]);
            let f = rng.random::<f32>();
            let c = [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f];
            let d = dist(a, b).max(1e-3);
            let u = [(b[0] - a[0]) / d, (b[1] - a[1]) / d];
            let r = dist(c, ego);
            if !(MIN_RANGE_M..=MAX_RANGE_M).contains(&r)
                || out.iter().any(|v: &PlacedVehicle| {
                    centre(&v.body).is_some_and(|q| dist(q, c) < MIN_SPACING_M)
                })
            {
                continue;
            }
            let half = [rng.random_range(1.9..2.5), rng.random_range(0.85..0.98)];
            let height = rng.random_range(1.4..1.9);
            let colour = rng.random_range(0..PALETTE.len()) as u32;
            out.push(PlacedVehicle {
                body: Vertical {
                    shape: Shape::Box {
                        c,
                        u,
                        half,
                        z0: 0.0,
                        z1: height,
                    },
                    class: PixelClass::Vehicle,
                    material: Material::VehicleBody,
                    index: colour,
                },
            });
            break;
        }
    }
    out
}

fn centre(v: &Vertical) -> Option<[f32; 2]> {
    match v.shape {
        Shape::Box { c, .. } => Some(c),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::test_maps::straight_road;

    #[test]
    fn vehicles_stand_on_the_road_away_from_the_ego_and_repeat_per_seed() {
        let scene = Scene::new(&straight_road());
        let mut look = Look::plain();
        look.vehicles = 5;
        look.seed = 42;
        let pose = Isometry2::new(nalgebra::Vector2::new(30.0, -1.75), 0.0);
        let a = place(&scene, &look, &pose);
        let b = place(&scene, &look, &pose);
        assert!(!a.is_empty());
        assert_eq!(a.len(), b.len());
        for (va, vb) in a.iter().zip(&b) {
            let (ca, cb) = (centre(&va.body).unwrap(), centre(&vb.body).unwrap());
            assert_eq!(ca, cb);
            let map = [
                ca[0] as f64 + scene.origin()[0],
                ca[1] as f64 + scene.origin()[1],
            ];
            assert!(map[1].abs() < 3.5, "on the road: {map:?}");
            assert!(
                ((map[0] - 31.4).powi(2) + (map[1] + 1.75).powi(2)).sqrt()
                    >= MIN_RANGE_M as f64 - 1e-3
            );
        }
        look.vehicles = 0;
        assert!(place(&scene, &look, &pose).is_empty());
    }
}
