//! Shared chains: one encode per tick per chain whatever the subscriber count, rate
//! divisors, joint subsets (levels of detail), joiners starting from a shared keyframe.

mod common;

use rigstream_anim::Transform;
use rigstream_codec::{
    ChainKey, ChainSource, CharacterChains, DecodedPose, Decoder, ErrorStats, PoseRef, Profile,
    channels_from_clip, sample_at_rate,
};

fn walk() -> (rigstream_assets::Asset, rigstream_codec::SampledPoses) {
    let a = common::asset("bvh/cmu_02_01_walk.bvh", 0.0564);
    let poses = sample_at_rate(&a.skeleton, &a.clips[0], 60.0).unwrap();
    (a, poses)
}

fn source(a: &rigstream_assets::Asset) -> ChainSource {
    ChainSource {
        parents: a.skeleton.parents().to_vec(),
        rest: a.skeleton.rest_pose().to_vec(),
        channels: channels_from_clip(&a.skeleton, &a.clips[0]),
        world: Default::default(),
        morph_defaults: vec![],
        physics: false,
    }
}

/// The chain of every joint on `profile` at every `rate_divisor`-th tick.
fn key(profile: Profile, rate_divisor: u32) -> ChainKey {
    ChainKey {
        profile,
        rate_divisor,
        joints: None,
    }
}

fn pose_ref<'a>(local: &'a [Transform]) -> PoseRef<'a> {
    PoseRef {
        world: Transform::IDENTITY,
        local,
        morph: &[],
        physics: 0.0,
    }
}

#[test]
fn many_subscribers_share_one_encode_and_the_same_bytes() {
    let (a, poses) = walk();
    let mut chains = CharacterChains::new(source(&a));
    let key = key(Profile::Preview, 1);
    let layout = chains.chain(&key).unwrap().layout.clone();
    let mut subscribers: Vec<Decoder> = (0..100).map(|_| Decoder::new(layout.clone())).collect();
    for (tick, (local, _)) in poses.iter().enumerate().take(60) {
        chains.encode_tick(tick as u64, &pose_ref(local)).unwrap();
        let (t, bytes) = chains.chain(&key).unwrap().latest().unwrap();
        for d in &mut subscribers {
            d.decode(t, &bytes).unwrap();
        }
        let again = chains.chain(&key).unwrap().latest().unwrap().1;
        assert!(
            bytes.as_ptr() == again.as_ptr(),
            "the same allocation for everyone"
        );
    }
    assert_eq!(
        chains.chain(&key).unwrap().frames_encoded,
        60,
        "one encode per tick, not per subscriber"
    );
}

#[test]
fn rate_divisors_encode_every_nth_tick_and_decode() {
    let (a, poses) = walk();
    let mut chains = CharacterChains::new(source(&a));
    let key = key(Profile::Exact, 3);
    let layout = chains.chain(&key).unwrap().layout.clone();
    let mut dec = Decoder::new(layout.clone());
    let mut last = None;
    for (tick, (local, _)) in poses.iter().enumerate().take(31) {
        chains.encode_tick(tick as u64, &pose_ref(local)).unwrap();
        let (t, bytes) = chains.chain(&key).unwrap().latest().unwrap();
        if last != Some(t) {
            dec.decode(t, &bytes).unwrap();
            last = Some(t);
        }
    }
    assert_eq!(
        chains.chain(&key).unwrap().frames_encoded,
        11,
        "ticks 0, 3, …, 30"
    );
    assert_eq!(dec.tick(), Some(30));
}

#[test]
fn joint_subsets_close_over_ancestors_and_stay_within_the_bound() {
    let (a, poses) = walk();
    let mut chains = CharacterChains::new(source(&a));
    let head = a.skeleton.find("Head").unwrap() as u16;
    let hand = a.skeleton.find("LeftHand").unwrap() as u16;
    let key = ChainKey {
        profile: Profile::Exact,
        rate_divisor: 1,
        joints: Some(vec![head, hand].into()),
    };
    let chain = chains.chain(&key).unwrap();
    let map = chain.joint_map.clone();
    let layout = chain.layout.clone();
    assert!(
        map.contains(&head) && map.contains(&hand) && map.contains(&0),
        "{map:?}"
    );
    assert!(
        map.len() < a.skeleton.joint_count() / 2,
        "a level of detail, not everything"
    );
    let mut dec = Decoder::new(layout.clone());
    let mut out = DecodedPose::new(&layout);
    let parents: Vec<u16> = layout.nodes[1..]
        .iter()
        .map(|n| {
            if n.parent == 0 {
                rigstream_anim::NO_PARENT
            } else {
                n.parent - 1
            }
        })
        .collect();
    let mut stats = ErrorStats::new();
    for (tick, (local, _)) in poses.iter().enumerate() {
        chains.encode_tick(tick as u64, &pose_ref(local)).unwrap();
        let (t, bytes) = chains.chain(&key).unwrap().latest().unwrap();
        dec.decode(t, &bytes).unwrap();
        dec.pose(&mut out).unwrap();
        let orig: Vec<Transform> = map.iter().map(|&j| local[j as usize]).collect();
        stats.add(
            &parents,
            (&Transform::IDENTITY, &out.world),
            (&orig, &out.local),
        );
    }
    assert!(stats.summary().max_m <= 1e-4, "{:?}", stats.summary());
}

#[test]
fn joiners_start_from_one_shared_keyframe_per_tick() {
    let (a, poses) = walk();
    let mut chains = CharacterChains::new(source(&a));
    let key = key(Profile::Exact, 1);
    let layout = chains.chain(&key).unwrap().layout.clone();
    assert!(
        chains.chain(&key).unwrap().join().is_err(),
        "nothing to join before the first frame"
    );
    let mut early = Decoder::new(layout.clone());
    let mut late: Vec<Decoder> = Vec::new();
    let (mut x, mut y) = (DecodedPose::new(&layout), DecodedPose::new(&layout));
    for (tick, (local, _)) in poses.iter().enumerate().take(80) {
        let tick = tick as u64;
        chains.encode_tick(tick, &pose_ref(local)).unwrap();
        let chain = chains.chain(&key).unwrap();
        let (t, bytes) = chain.latest().unwrap();
        early.decode(t, &bytes).unwrap();
        for d in &mut late {
            d.decode(t, &bytes).unwrap();
        }
        if tick == 40 {
            let (k1, kf1) = chain.join().unwrap();
            let (_, kf2) = chain.join().unwrap();
            assert!(
                kf1.as_ptr() == kf2.as_ptr(),
                "joiners at one tick share the keyframe"
            );
            for _ in 0..3 {
                let mut d = Decoder::new(layout.clone());
                d.decode(k1, &kf1).unwrap();
                late.push(d);
            }
        }
    }
    assert_eq!(chains.chain(&key).unwrap().keyframes_encoded, 1);
    early.pose(&mut x).unwrap();
    for d in &late {
        d.pose(&mut y).unwrap();
        assert_eq!(
            x, y,
            "joiners decode exactly what the first subscriber does"
        );
    }
}

#[test]
fn chains_of_many_characters_encode_in_batches_and_a_bad_pose_fails_alone() {
    let (a, poses) = walk();
    let key = key(Profile::Exact, 1);
    // 20 characters of one rig, each at its own phase; character 3 gets a short pose once.
    let mut characters: Vec<CharacterChains> =
        (0..20).map(|_| CharacterChains::new(source(&a))).collect();
    let layout = characters[0].chain(&key).unwrap().layout.clone();
    for c in &mut characters[1..] {
        c.chain(&key).unwrap();
    }
    let hashes: Vec<u64> = characters
        .iter_mut()
        .map(|c| c.get_mut(&key).unwrap().layout_hash())
        .collect();
    assert!(
        hashes.iter().all(|&h| h == hashes[0]),
        "one rig, one layout hash"
    );
    let mut decoders: Vec<Decoder> = (0..20).map(|_| Decoder::new(layout.clone())).collect();
    let short = &poses[0].0[..5];
    let mut scratch = rigstream_codec::BatchScratch::default();
    let parents = a.skeleton.parents();
    for tick in 0..40u64 {
        let locals: Vec<&[Transform]> = (0..20)
            .map(|i| {
                if i == 3 && tick == 10 {
                    short
                } else {
                    poses[(tick as usize + i * 7) % poses.len()].0.as_slice()
                }
            })
            .collect();
        let mut work: Vec<_> = characters
            .iter_mut()
            .zip(&locals)
            .flat_map(|(c, local)| c.due(tick).map(move |chain| (chain, pose_ref(local))))
            .collect();
        let results = rigstream_codec::encode_chains(&mut work, tick, &mut scratch);
        drop(work);
        for (i, r) in results.iter().enumerate() {
            if i == 3 && tick == 10 {
                assert_eq!(r.as_ref().unwrap_err().code(), "pose_mismatch");
                // The chain keeps its last frame; its next delta spans the gap.
                assert_eq!(characters[i].get_mut(&key).unwrap().latest().unwrap().0, 9);
                continue;
            }
            r.as_ref().unwrap();
            let (t, bytes) = characters[i].get_mut(&key).unwrap().latest().unwrap();
            assert_eq!(t, tick);
            decoders[i].decode(t, &bytes).unwrap();
            let mut out = DecodedPose::new(&layout);
            decoders[i].pose(&mut out).unwrap();
            let mut stats = ErrorStats::new();
            stats.add(
                parents,
                (&Transform::IDENTITY, &out.world),
                (locals[i], &out.local),
            );
            assert!(
                stats.summary().max_m <= layout.bound_m,
                "character {i} tick {tick}"
            );
        }
    }
    assert_eq!(characters[3].get_mut(&key).unwrap().frames_encoded, 39);
    assert_eq!(characters[0].get_mut(&key).unwrap().frames_encoded, 40);
}

#[test]
fn a_chain_lives_while_a_subscriber_retains_it() {
    let (a, poses) = walk();
    let mut chains = CharacterChains::new(source(&a));
    let key = key(Profile::Preview, 1);
    chains.retain(&key).unwrap();
    chains.retain(&key).unwrap();
    chains.encode_tick(0, &pose_ref(&poses[0].0)).unwrap();
    assert!(!chains.release(&key), "one user is left");
    assert_eq!(chains.len(), 1);
    assert!(
        chains.get_mut(&key).unwrap().latest().is_some(),
        "the remaining user keeps the chain's state"
    );
    assert!(chains.release(&key), "the last user drops it");
    assert!(chains.is_empty());
    assert!(!chains.release(&key), "a key nobody holds is ignored");
    let bad = ChainKey {
        rate_divisor: 0,
        ..key
    };
    assert!(chains.retain(&bad).is_err());
    assert!(
        chains.is_empty(),
        "a chain that cannot be built gains no user"
    );
}
