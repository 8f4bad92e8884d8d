//! The public and the private part of the benchmark's frames. A submission's scores on
//! the public part are shown at once; the private part's only once the operator
//! publishes them, so that a method cannot climb the hidden labels one upload at a
//! time.
//!
//! The split is by blocks of consecutive frames, not by single frames: neighbouring
//! frames of a video are nearly the same picture, so a frame-by-frame split would let
//! the public part stand in for the private one. Each sequence's scored frames are cut
//! into blocks of `block_frames`; the blocks of all sequences are shuffled with a seeded
//! generator (SplitMix64, Fisher-Yates) and the first `floor(blocks * private_share)`
//! are private. The same annotations, seed, block length and share always give the
//! same split.

use mroi_tools::predictions::{Benchmark, Predictions, Scores};
use std::collections::HashSet;

/// Which frames are private.
#[derive(Clone, Debug)]
pub struct Split {
    private: HashSet<u64>,
    /// Scored frames in the public part.
    pub public_frames: usize,
    /// Scored frames in the private part.
    pub private_frames: usize,
    /// Objects in the public part's frames.
    pub public_objects: usize,
    /// Objects in the private part's frames.
    pub private_objects: usize,
}

/// SplitMix64 (Steele, Lea and Flood), the seeded shuffle's generator.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}

impl Split {
    /// The split of `benchmark`'s scored frames (see the module's documentation);
    /// `block_frames` at least 1, `private_share` in [0, 1].
    pub fn new(benchmark: &Benchmark, seed: u64, block_frames: usize, private_share: f64) -> Self {
        let block_frames = block_frames.max(1);
        // Blocks in dataset order: consecutive scored frames of one sequence.
        let mut blocks: Vec<Vec<(u64, usize)>> = Vec::new();
        let mut last_sequence = None;
        for (id, sequence, objects) in benchmark.scored() {
            let full = blocks.last().is_none_or(|b| b.len() >= block_frames);
            if full || last_sequence != Some(sequence) {
                blocks.push(Vec::new());
            }
            last_sequence = Some(sequence);
            if let Some(block) = blocks.last_mut() {
                block.push((id, objects));
            }
        }
        let mut order: Vec<usize> = (0..blocks.len()).collect();
        let mut random = SplitMix64(seed);
        for i in (1..order.len()).rev() {
            let j = (random.next() % (i as u64 + 1)) as usize;
            order.swap(i, j);
        }
        let share = if private_share.is_finite() {
            private_share.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let private_blocks = (blocks.len() as f64 * share).floor() as usize;
        let mut split = Split {
            private: HashSet::new(),
            public_frames: 0,
            private_frames: 0,
            public_objects: 0,
            private_objects: 0,
        };
        for (rank, &b) in order.iter().enumerate() {
            for &(id, objects) in &blocks[b] {
                if rank < private_blocks {
                    split.private.insert(id);
                    split.private_frames += 1;
                    split.private_objects += objects;
                } else {
                    split.public_frames += 1;
                    split.public_objects += objects;
                }
            }
        }
        split
    }

    /// Whether the frame `image_id` is in the private part.
    pub fn is_private(&self, image_id: u64) -> bool {
        self.private.contains(&image_id)
    }

    /// A checked file's scores on the public part and (where there is one) the
    /// private part.
    pub fn score(
        &self,
        benchmark: &Benchmark,
        predictions: &Predictions,
    ) -> (Scores, Option<Scores>) {
        let part = |private: bool| Predictions {
            method: predictions.method.clone(),
            frames: predictions
                .frames
                .iter()
                .filter(|f| self.is_private(f.image_id) == private)
                .cloned()
                .collect(),
        };
        let public = benchmark.score(&part(false));
        let private = (self.private_frames > 0).then(|| benchmark.score(&part(true)));
        (public, private)
    }
}
