//! Pixel formats a camera may deliver, and their sizes.

use serde::{Deserialize, Serialize};

/// What the bytes of a frame are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelFormat {
    /// Interleaved 8-bit R, G, B; rows top to bottom, no padding (V4L2 `RGB3`).
    Rgb24,
    /// 4:2:2 Y0 U Y1 V, two pixels in four bytes (V4L2 `YUYV`).
    Yuyv,
    /// One baseline JPEG per frame (V4L2 `MJPG`); its size varies.
    Mjpeg,
}

impl PixelFormat {
    /// Every format, for messages.
    pub const ALL: [PixelFormat; 3] = [PixelFormat::Rgb24, PixelFormat::Yuyv, PixelFormat::Mjpeg];

    /// The V4L2 four-character code.
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            PixelFormat::Rgb24 => *b"RGB3",
            PixelFormat::Yuyv => *b"YUYV",
            PixelFormat::Mjpeg => *b"MJPG",
        }
    }

    /// The name used in profiles and replay indexes.
    pub fn key(self) -> &'static str {
        match self {
            PixelFormat::Rgb24 => "rgb24",
            PixelFormat::Yuyv => "yuyv",
            PixelFormat::Mjpeg => "mjpeg",
        }
    }

    /// Exact byte length of a `width x height` frame; `None` for MJPEG, whose length varies.
    /// YUYV needs an even width.
    pub fn frame_len(self, width: u32, height: u32) -> Option<usize> {
        let px = width as usize * height as usize;
        match self {
            PixelFormat::Rgb24 => Some(px * 3),
            PixelFormat::Yuyv => Some(px * 2),
            PixelFormat::Mjpeg => None,
        }
    }

    /// The most bytes a `width x height` frame may take: the buffer capacity allocated once.
    /// An MJPEG frame larger than the raw RGB image is not a camera frame.
    pub fn max_len(self, width: u32, height: u32) -> usize {
        self.frame_len(width, height)
            .unwrap_or(width as usize * height as usize * 3)
    }
}

impl std::fmt::Display for PixelFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.key())
    }
}
