//! The float functions `core` lacks. With `std` they are std's own, so a host build computes
//! exactly what it did before the crate became `no_std`; without it, libm's. (`f` marks the
//! f32 forms, as in libm.)

#[cfg(feature = "std")]
mod imp {
    #[inline]
    pub fn floor(x: f64) -> f64 {
        x.floor()
    }
    #[inline]
    pub fn ceil(x: f64) -> f64 {
        x.ceil()
    }
    #[inline]
    pub fn hypot(x: f64, y: f64) -> f64 {
        x.hypot(y)
    }
    #[inline]
    pub fn atan2(y: f64, x: f64) -> f64 {
        y.atan2(x)
    }
    #[inline]
    pub fn sin_cos(x: f64) -> (f64, f64) {
        x.sin_cos()
    }
    #[inline]
    pub fn floorf(x: f32) -> f32 {
        x.floor()
    }
    #[inline]
    pub fn ceilf(x: f32) -> f32 {
        x.ceil()
    }
    #[inline]
    pub fn hypotf(x: f32, y: f32) -> f32 {
        x.hypot(y)
    }
}

#[cfg(not(feature = "std"))]
mod imp {
    #[inline]
    pub fn floor(x: f64) -> f64 {
        libm::floor(x)
    }
    #[inline]
    pub fn ceil(x: f64) -> f64 {
        libm::ceil(x)
    }
    #[inline]
    pub fn hypot(x: f64, y: f64) -> f64 {
        libm::hypot(x, y)
    }
    #[inline]
    pub fn atan2(y: f64, x: f64) -> f64 {
        libm::atan2(y, x)
    }
    #[inline]
    pub fn sin_cos(x: f64) -> (f64, f64) {
        libm::sincos(x)
    }
    #[inline]
    pub fn floorf(x: f32) -> f32 {
        libm::floorf(x)
    }
    #[inline]
    pub fn ceilf(x: f32) -> f32 {
        libm::ceilf(x)
    }
    #[inline]
    pub fn hypotf(x: f32, y: f32) -> f32 {
        libm::hypotf(x, y)
    }
}

pub(crate) use imp::{atan2, ceil, ceilf, floor, floorf, hypot, hypotf, sin_cos};
