//! Every random draw of a stage comes from a generator seeded by the run
//! seed, the stage and the purpose (DESIGN §7): one system's draws never
//! shift another's, and no generator state crosses a stage.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A generator for one purpose of one stage.
pub fn stage_rng(seed: u64, stage: u32, purpose: u64) -> ChaCha8Rng {
    let mix = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((stage as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F))
        .wrapping_add(purpose.wrapping_mul(0x1656_67B1_9E37_79F9));
    ChaCha8Rng::seed_from_u64(mix)
}
