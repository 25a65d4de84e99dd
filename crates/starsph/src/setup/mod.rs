//! Particle generators. (Being written.)
