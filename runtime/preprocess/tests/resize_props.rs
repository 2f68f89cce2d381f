//! Properties of the crop-and-resize over any frame size and any crop that fits it: the
//! resizer is built or refused with `RatioTooFine` (the only refusal for a valid spec), the
//! output has exactly the model's size, every output value lies within its source crop's range
//! per channel, and a flat image stays flat.

use bevloc_preprocess::{PreprocessError, PreprocessSpec, Resizer};
use proptest::prelude::*;

/// A source size, a crop inside it and an output no larger than the crop.
fn case() -> impl Strategy<Value = (u32, u32, PreprocessSpec)> {
    (1u32..=96, 1u32..=64).prop_flat_map(|(w, h)| {
        (0..w, 0..h).prop_flat_map(move |(x, y)| {
            (1..=w - x, 1..=h - y).prop_flat_map(move |(cw, ch)| {
                (1..=cw, 1..=ch).prop_map(move |(ow, oh)| {
                    let spec = PreprocessSpec {
                        crop_x: x,
                        crop_y: y,
                        crop_w: cw,
                        crop_h: ch,
                        out_w: ow,
                        out_h: oh,
                    };
                    (w, h, spec)
                })
            })
        })
    })
}

proptest! {
    // A fixed seed: the same cases on every run, so CI cannot be flaky; change the seed to
    // explore further.
    #![proptest_config(ProptestConfig {
        cases: 400,
        rng_seed: proptest::test_runner::RngSeed::Fixed(20261220),
        ..ProptestConfig::default()
    })]

    #[test]
    fn any_frame_size_resizes_into_the_model_input(
        (w, h, spec) in case(),
        seed in any::<u64>(),
    ) {
        let r = match Resizer::new(spec, w, h) {
            Ok(r) => r,
            Err(PreprocessError::RatioTooFine { .. }) => return Ok(()),
            Err(e) => panic!("{spec:?} on {w}x{h}: {e}"),
        };
        prop_assert_eq!(r.dst_len(), (spec.out_w * spec.out_h * 3) as usize);
        // A deterministic pseudo-random image (xorshift), so shrinking replays the same one.
        let mut state = seed | 1;
        let src: Vec<u8> = (0..r.src_len())
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state as u8
            })
            .collect();
        let mut dst = vec![0u8; r.dst_len()];
        r.run(&src, &mut dst).unwrap();
        let src = &src;
        for c in 0..3 {
            let crop = (spec.crop_y..spec.crop_y + spec.crop_h).flat_map(|y| {
                (spec.crop_x..spec.crop_x + spec.crop_w)
                    .map(move |x| src[((y * w + x) * 3 + c) as usize])
            });
            let (lo, hi) = crop.fold((u8::MAX, 0), |(lo, hi), v| (lo.min(v), hi.max(v)));
            for px in dst.chunks_exact(3) {
                prop_assert!((lo..=hi).contains(&px[c as usize]), "channel {} {} outside {}..={}", c, px[c as usize], lo, hi);
            }
        }
        let flat = vec![77u8; r.src_len()];
        r.run(&flat, &mut dst).unwrap();
        prop_assert!(dst.iter().all(|&v| v == 77));
    }
}
