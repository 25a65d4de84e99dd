//! Snapshot input and output. (Being written.)
