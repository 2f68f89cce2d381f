//! Properties of the map encoder over generated local maps: whatever a buffer held before,
//! encoding writes the same tensor (the padding is written, not inherited); the padding is
//! exactly zero, so a masked model reads nothing from it; each element's vectors fill a prefix
//! of its slot and the element mask says which slots hold any; and the element order of the
//! local map does not change which tensor comes out.

use bevloc_map_core::encode::{MapTensorMut, encode_into};
use bevloc_map_core::{
    BevRange, DashPhase, ElementClass, LocalMap, MAX_ELEMENTS, MAX_VECTORS, MapTensor, Shape,
    encode, query::RunSpec,
};
use proptest::prelude::*;

/// One element: class, shape, and its runs' points (vehicle frame, m) and end flags.
type Element = (usize, usize, Vec<(Vec<[f32; 2]>, bool, bool)>);

fn element() -> impl Strategy<Value = Element> {
    let point = (-40.0f32..40.0, -20.0f32..20.0).prop_map(|(x, y)| [x, y]);
    let run = (
        prop::collection::vec(point, 1..12),
        any::<bool>(),
        any::<bool>(),
    );
    (0usize..5, 0usize..3, prop::collection::vec(run, 1..4))
}

/// The elements with ids 0, 1, ... in order.
fn local_map(elements: &[Element]) -> Box<LocalMap> {
    let numbered: Vec<(usize, Element)> = elements.iter().cloned().enumerate().collect();
    local_map_with_ids(&numbered)
}

/// The elements in the given order, each with its own id.
fn local_map_with_ids(elements: &[(usize, Element)]) -> Box<LocalMap> {
    let mut local = LocalMap::new_boxed();
    for (id, (class, shape, runs)) in elements {
        let specs: Vec<RunSpec<'_>> = runs
            .iter()
            .map(|(points, start_is_real, end_is_real)| RunSpec {
                points,
                start_is_real: *start_is_real,
                end_is_real: *end_is_real,
            })
            .collect();
        // A pool that fills up refuses the element whole; the rest of the map still encodes.
        let _ = local.push_element(
            *id as i64,
            ElementClass::ALL[*class],
            [Shape::Point, Shape::Polyline, Shape::Polygon][*shape],
            DashPhase::Solid,
            &specs,
        );
    }
    local
}

proptest! {
    // A fixed seed: the same cases on every run, so CI cannot be flaky; change the seed to
    // explore further.
    #![proptest_config(ProptestConfig {
        cases: 300,
        rng_seed: proptest::test_runner::RngSeed::Fixed(20261220),
        ..ProptestConfig::default()
    })]

    #[test]
    fn stale_buffers_never_change_the_tensor(
        elements in prop::collection::vec(element(), 0..48),
        stale in any::<f32>(),
    ) {
        let local = local_map(&elements);
        let mut clean = MapTensor::new_boxed();
        let stats = encode(&local, &BevRange::PAPER, &mut clean);
        let n = MAX_ELEMENTS * MAX_VECTORS;
        let (mut data, mut em, mut vm) = (vec![stale; n * 8], vec![stale; MAX_ELEMENTS], vec![stale; n]);
        let view = MapTensorMut::from_flat(&mut data, &mut em, &mut vm).unwrap();
        prop_assert_eq!(encode_into(&local, &BevRange::PAPER, view), stats);
        let flat = clean.as_flat();
        // Bit for bit, NaN stale values included.
        prop_assert!(data.iter().zip(flat.data).all(|(a, b)| a.to_bits() == b.to_bits()));
        prop_assert!(em.iter().zip(flat.element_mask).all(|(a, b)| a.to_bits() == b.to_bits()));
        prop_assert!(vm.iter().zip(flat.vector_mask).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn padding_is_zero_and_masks_are_prefixes(elements in prop::collection::vec(element(), 0..48)) {
        let local = local_map(&elements);
        let mut t = MapTensor::new_boxed();
        encode(&local, &BevRange::PAPER, &mut t);
        for e in 0..MAX_ELEMENTS {
            let count = t.vector_count(e);
            let mask = &t.vector_mask[e];
            prop_assert!(mask[..count].iter().all(|&m| m == 1.0), "slot {e}: mask not a prefix");
            prop_assert!(mask[count..].iter().all(|&m| m == 0.0), "slot {e}: mask not a prefix");
            prop_assert_eq!(t.element_mask[e], if count > 0 { 1.0 } else { 0.0 });
            prop_assert!(t.data[e][count..].iter().flatten().all(|&v| v == 0.0), "slot {e}: padding not zero");
            prop_assert!(t.data[e][..count].iter().flatten().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn the_local_maps_element_order_does_not_matter(
        elements in prop::collection::vec(element(), 0..20),
        rotate in 0usize..20,
    ) {
        // Ids travel with their elements, so the sort key (tier, distance, id) sees the same set.
        let numbered: Vec<(usize, Element)> = elements.into_iter().enumerate().collect();
        let mut turned = numbered.clone();
        if !turned.is_empty() {
            let k = rotate % turned.len();
            turned.rotate_left(k);
        }
        let (mut a, mut b) = (MapTensor::new_boxed(), MapTensor::new_boxed());
        encode(&local_map_with_ids(&numbered), &BevRange::PAPER, &mut a);
        encode(&local_map_with_ids(&turned), &BevRange::PAPER, &mut b);
        prop_assert!(*a == *b);
    }
}
