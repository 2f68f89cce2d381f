//! `topdown.png`: the map elements of one query, drawn in the vehicle frame.
//!
//! The picture is what the model's map branch sees: the runtime's own query result, clipped to
//! the BEV range. Vehicle x (forward) points up the image and y (left) points left, so the
//! image reads like a map held in the driving direction.

use bevloc_map::{BevRange, ElementClass, LocalMap};
use image::{Rgb, RgbImage};

/// Metres per top-down pixel.
pub const TOPDOWN_M_PER_PX: f64 = 0.1;

const BACKGROUND: Rgb<u8> = Rgb([40, 40, 40]);
const GRID: Rgb<u8> = Rgb([55, 55, 55]);
const VEHICLE: Rgb<u8> = Rgb([0, 200, 255]);

/// The colour of each class (also listed in `board` docs of `bevloc-host render`).
pub fn class_colour(class: ElementClass) -> Rgb<u8> {
    match class {
        ElementClass::Boundary => Rgb([230, 60, 60]),
        ElementClass::Divider => Rgb([240, 240, 240]),
        ElementClass::StopLine => Rgb([255, 200, 0]),
        ElementClass::Crossing => Rgb([80, 200, 80]),
        ElementClass::Pole => Rgb([200, 80, 255]),
    }
}

/// Maps vehicle-frame metres to image pixels (column, row).
struct Frame {
    range: BevRange,
    m_per_px: f64,
}

impl Frame {
    fn px(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        (
            (self.range.y_max_m - y_m) / self.m_per_px,
            (self.range.x_max_m - x_m) / self.m_per_px,
        )
    }
}

/// Draws `local` (a query result in the vehicle frame) over `range` at `m_per_px`.
pub fn draw_topdown(local: &LocalMap, range: &BevRange, m_per_px: f64) -> RgbImage {
    let w = ((range.y_max_m - range.y_min_m) / m_per_px)
        .round()
        .max(1.0) as u32;
    let h = ((range.x_max_m - range.x_min_m) / m_per_px)
        .round()
        .max(1.0) as u32;
    let mut img = RgbImage::from_pixel(w, h, BACKGROUND);
    let f = Frame {
        range: *range,
        m_per_px,
    };

    // A 10 m grid, so distances can be read off the picture.
    let mut x = (range.x_min_m / 10.0).ceil() * 10.0;
    while x <= range.x_max_m {
        line(
            &mut img,
            f.px(x, range.y_min_m),
            f.px(x, range.y_max_m),
            0.5,
            GRID,
        );
        x += 10.0;
    }
    let mut y = (range.y_min_m / 10.0).ceil() * 10.0;
    while y <= range.y_max_m {
        line(
            &mut img,
            f.px(range.x_min_m, y),
            f.px(range.x_max_m, y),
            0.5,
            GRID,
        );
        y += 10.0;
    }

    for element in local.elements() {
        let colour = class_colour(element.class);
        for run in local.runs(element) {
            let pts = local.points(run);
            if let [p] = pts {
                disc(&mut img, f.px(p[0] as f64, p[1] as f64), 3.0, colour);
            }
            for seg in pts.windows(2) {
                let a = f.px(seg[0][0] as f64, seg[0][1] as f64);
                let b = f.px(seg[1][0] as f64, seg[1][1] as f64);
                line(&mut img, a, b, 1.2, colour);
            }
        }
    }

    // The vehicle: a 4.5 m x 1.9 m outline from 1 m behind the rear axle, and a nose mark.
    let corners = [(-1.0, 0.95), (3.5, 0.95), (3.5, -0.95), (-1.0, -0.95)];
    for i in 0..4 {
        let (a, b) = (corners[i], corners[(i + 1) % 4]);
        line(&mut img, f.px(a.0, a.1), f.px(b.0, b.1), 1.0, VEHICLE);
    }
    line(&mut img, f.px(3.5, 0.95), f.px(4.5, 0.0), 1.0, VEHICLE);
    line(&mut img, f.px(3.5, -0.95), f.px(4.5, 0.0), 1.0, VEHICLE);
    disc(&mut img, f.px(0.0, 0.0), 2.0, VEHICLE);
    img
}

/// A line of half-width `r` pixels, drawn as discs along it (simple, and thick enough lines
/// look the same at any angle).
fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), r: f64, c: Rgb<u8>) {
    let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    let steps = (len / 0.5).ceil().max(1.0) as usize;
    for i in 0..=steps {
        let t = i as f64 / steps as f64;
        disc(img, (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t), r, c);
    }
}

fn disc(img: &mut RgbImage, p: (f64, f64), r: f64, c: Rgb<u8>) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let (x0, x1) = ((p.0 - r).floor() as i64, (p.0 + r).ceil() as i64);
    let (y0, y1) = ((p.1 - r).floor() as i64, (p.1 + r).ceil() as i64);
    for y in y0.max(0)..=y1.min(h - 1) {
        for x in x0.max(0)..=x1.min(w - 1) {
            let (dx, dy) = (x as f64 - p.0, y as f64 - p.1);
            if dx * dx + dy * dy <= r * r {
                img.put_pixel(x as u32, y as u32, c);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevloc_map::{DashPhase, RunSpec, Shape};

    #[test]
    fn forward_is_up_and_left_is_left() {
        let mut local = LocalMap::new_boxed();
        // A pole 20 m ahead and 10 m to the left.
        local
            .push_element(
                1,
                ElementClass::Pole,
                Shape::Point,
                DashPhase::Solid,
                &[RunSpec {
                    points: &[[20.0, 10.0]],
                    start_is_real: true,
                    end_is_real: true,
                }],
            )
            .unwrap();
        let img = draw_topdown(&local, &BevRange::PAPER, TOPDOWN_M_PER_PX);
        assert_eq!(img.dimensions(), (300, 600));
        // x = 20 -> row (30 - 20) / 0.1 = 100; y = 10 -> column (15 - 10) / 0.1 = 50.
        assert_eq!(*img.get_pixel(50, 100), class_colour(ElementClass::Pole));
        assert_eq!(*img.get_pixel(245, 495), BACKGROUND);
        // The vehicle's origin sits at the image centre.
        assert_eq!(*img.get_pixel(150, 300), VEHICLE);
    }
}
