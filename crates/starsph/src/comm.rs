//! Communication between ranks: the few collective operations the distributed algorithms need,
//! as a trait, with a one-rank implementation and an in-process one whose ranks are threads.
//!
//! # The operations
//! [`Communicator`] offers reductions (an exact `u64` sum, `f64` minimum and maximum, element by
//! element over equal-length buffers), an all-to-all exchange of one buffer per pair of ranks, and
//! a barrier. Every rank must call the same operations in the same order (they are collective);
//! a rank that calls another operation, passes a buffer of another length, or leaves the group
//! makes the operation fail with [`Error::Communication`] on every rank instead of hanging.
//!
//! The result of a reduction is the same on every rank and does not depend on timing or on the
//! order in which the ranks' values are combined: the `u64` sum is exact (an overflow is an
//! error, not a wrap), and the minimum and maximum ([`min_f64`], [`max_f64`]) follow the order of
//! `f64::total_cmp` among numbers, so that `−0 < +0` and even the sign of a zero
//! (`f64::min(0.0, -0.0)` may give either) is the same on every rank and in every run; a NaN is
//! ignored unless every rank has one there, as with `f64::min`. Both are commutative and
//! associative on the bits, so any combination order gives the same bits.
//!
//! The all-to-all moves buffers of [`Plain`] values, types that may be sent as their bytes.
//!
//! # Implementations
//! - [`SingleProcess`]: one rank; every operation is the identity.
//! - [`InProcess`]: `K` ranks in one process, one thread each, created together by
//!   [`InProcess::group`] and sharing one slot per rank behind a mutex, with a barrier built on a
//!   condition variable. A rank deposits its buffer, waits until all have, reads what it needs
//!   (all slots in rank order), and waits again before the slots are reused. A communicator that
//!   is dropped (its thread returns early or panics) marks the group broken, so the others' next
//!   operation fails instead of waiting forever. [`run_ranks`] runs a closure on `K` such ranks
//!   and collects the results in rank order.
//! - `mpi_comm::MpiCommunicator` (with the cargo feature `mpi`): the ranks of an MPI job, with the
//!   same guarantees (the reductions on `u64` bits, the ranks' agreement on each call checked by
//!   a small reduction before the payload moves).
//!
//! Dependencies: [`error`](crate::error).

use std::any::Any;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use crate::error::{Error, Result};

/// A type whose values may be sent between ranks as their bytes and rebuilt from bytes.
///
/// # Safety
/// The type has no padding bytes (every byte of a value is initialized) and every bit pattern of
/// its size is a valid value, so that a buffer of it may be viewed as bytes, sent, and the bytes
/// received copied back into a buffer of the type. It holds no pointers or references (an
/// address means nothing in another process), so that a value means the same on every rank.
pub unsafe trait Plain: Copy + Send + Sync + 'static {}

// SAFETY: integers and floats have no padding, and every bit pattern is a value (a float's may be
// a NaN).
unsafe impl Plain for u8 {}
// SAFETY: as for `u8`.
unsafe impl Plain for u32 {}
// SAFETY: as for `u8`.
unsafe impl Plain for u64 {}
// SAFETY: as for `u8`.
unsafe impl Plain for usize {}
// SAFETY: as for `u8`.
unsafe impl Plain for i64 {}
// SAFETY: as for `u8`.
unsafe impl Plain for f64 {}
// SAFETY: an array's elements follow each other without gaps (its size is `N` times the element's,
// whose size is a multiple of its alignment), so an array of a type without padding has none,
// and its bit patterns are those of `N` elements, each valid.
unsafe impl<T: Plain, const N: usize> Plain for [T; N] {}
// SAFETY: two fields of the same size and alignment leave no room for padding (checked below:
// the pair is exactly two `usize`), and every pair of valid `usize` values is a valid pair.
unsafe impl Plain for (usize, usize) {}
const _: () = assert!(std::mem::size_of::<(usize, usize)>() == 2 * std::mem::size_of::<usize>());

/// The 64 bits of `x` mapped so that unsigned integer order is the order of `f64::total_cmp`.
pub(crate) fn ordered_bits(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 {
        !b
    } else {
        b | (1 << 63)
    }
}

/// The inverse of [`ordered_bits`].
pub(crate) fn from_ordered_bits(u: u64) -> f64 {
    if u >> 63 == 1 {
        f64::from_bits(u & !(1 << 63))
    } else {
        f64::from_bits(!u)
    }
}

/// The key under which a minimum compares `x`: `f64::total_cmp` order, a NaN above everything.
/// 0 and `u64::MAX` are the keys of NaNs only.
pub(crate) fn min_key(x: f64) -> u64 {
    if x.is_nan() {
        u64::MAX
    } else {
        ordered_bits(x)
    }
}

/// The key under which a maximum compares `x`: `f64::total_cmp` order, a NaN below everything.
pub(crate) fn max_key(x: f64) -> u64 {
    if x.is_nan() {
        0
    } else {
        ordered_bits(x)
    }
}

/// The value of a key of [`min_key`] or [`max_key`]: `f64::NAN` for the keys of NaNs.
pub(crate) fn from_key(u: u64) -> f64 {
    if u == 0 || u == u64::MAX {
        f64::NAN
    } else {
        from_ordered_bits(u)
    }
}

/// The minimum of two values as the reductions take it: the smaller in the order of
/// `f64::total_cmp` (so `min_f64(0.0, -0.0)` is `-0.0`), a NaN ignored unless both are NaN
/// (then `f64::NAN`). Commutative and associative on the bits.
pub fn min_f64(a: f64, b: f64) -> f64 {
    from_key(min_key(a).min(min_key(b)))
}

/// The maximum of two values as the reductions take it: the larger in the order of
/// `f64::total_cmp` (so `max_f64(0.0, -0.0)` is `0.0`), a NaN ignored unless both are NaN
/// (then `f64::NAN`). Commutative and associative on the bits.
pub fn max_f64(a: f64, b: f64) -> f64 {
    from_key(max_key(a).max(max_key(b)))
}

/// The collective operations between the ranks of a group. All ranks must call the same
/// operations in the same order.
pub trait Communicator {
    /// This rank, `0..size()`.
    fn rank(&self) -> usize;

    /// Number of ranks in the group (at least 1).
    fn size(&self) -> usize;

    /// Replaces each entry by its sum over all ranks (exact).
    ///
    /// # Errors
    /// [`Error::Communication`] if the ranks' buffers differ in length, a sum overflows `u64`,
    /// or the group is broken.
    fn all_reduce_sum_u64(&self, values: &mut [u64]) -> Result<()>;

    /// Replaces each entry by its minimum over all ranks, as [`min_f64`] takes it.
    ///
    /// # Errors
    /// [`Error::Communication`] if the ranks' buffers differ in length or the group is broken.
    fn all_reduce_min_f64(&self, values: &mut [f64]) -> Result<()>;

    /// Replaces each entry by its maximum over all ranks, as [`max_f64`] takes it.
    ///
    /// # Errors
    /// [`Error::Communication`] if the ranks' buffers differ in length or the group is broken.
    fn all_reduce_max_f64(&self, values: &mut [f64]) -> Result<()>;

    /// Sends `send[r]` to rank `r` (one buffer for each rank, this one included) and returns the
    /// buffers received, `received[r]` from rank `r`.
    ///
    /// # Errors
    /// [`Error::Communication`] if `send` does not hold `size()` buffers on some rank, the ranks
    /// exchange different types, or the group is broken.
    fn all_to_all<T: Plain>(&self, send: Vec<Vec<T>>) -> Result<Vec<Vec<T>>>;

    /// Returns once every rank has called it.
    ///
    /// # Errors
    /// [`Error::Communication`] if the group is broken.
    fn barrier(&self) -> Result<()>;
}

fn comm_error(message: impl Into<String>) -> Error {
    Error::Communication {
        message: message.into(),
    }
}

/// A group of one rank: reductions leave their buffers as they are, the all-to-all returns what
/// it was given.
#[derive(Clone, Copy, Debug, Default)]
pub struct SingleProcess;

impl Communicator for SingleProcess {
    fn rank(&self) -> usize {
        0
    }

    fn size(&self) -> usize {
        1
    }

    fn all_reduce_sum_u64(&self, _values: &mut [u64]) -> Result<()> {
        Ok(())
    }

    fn all_reduce_min_f64(&self, _values: &mut [f64]) -> Result<()> {
        Ok(())
    }

    fn all_reduce_max_f64(&self, _values: &mut [f64]) -> Result<()> {
        Ok(())
    }

    fn all_to_all<T: Plain>(&self, send: Vec<Vec<T>>) -> Result<Vec<Vec<T>>> {
        if send.len() != 1 {
            return Err(comm_error(format!(
                "all_to_all on rank 0: {} send buffers for 1 rank",
                send.len()
            )));
        }
        Ok(send)
    }

    fn barrier(&self) -> Result<()> {
        Ok(())
    }
}

type Slot = Option<Box<dyn Any + Send>>;

struct State {
    /// One deposited buffer per rank.
    slots: Vec<Slot>,
    /// Ranks waiting at the barrier of the current generation.
    arrived: usize,
    /// Number of barriers completed.
    generation: u64,
    /// Set when a rank has left the group.
    broken: Option<usize>,
}

struct Shared {
    size: usize,
    state: Mutex<State>,
    turn: Condvar,
}

/// One rank of a group of `K` ranks in the same process (module docs). Created by
/// [`InProcess::group`]; each communicator is moved into its own thread.
pub struct InProcess {
    rank: usize,
    shared: Arc<Shared>,
}

impl std::fmt::Debug for InProcess {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InProcess")
            .field("rank", &self.rank)
            .field("size", &self.shared.size)
            .finish()
    }
}

impl InProcess {
    /// The `ranks` communicators of a new group, rank 0 first.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `ranks` for `ranks = 0`.
    pub fn group(ranks: usize) -> Result<Vec<InProcess>> {
        if ranks == 0 {
            return Err(Error::InvalidParameter {
                name: "ranks".into(),
                message: "must be at least 1".into(),
            });
        }
        let shared = Arc::new(Shared {
            size: ranks,
            state: Mutex::new(State {
                slots: (0..ranks).map(|_| None).collect(),
                arrived: 0,
                generation: 0,
                broken: None,
            }),
            turn: Condvar::new(),
        });
        Ok((0..ranks)
            .map(|rank| InProcess {
                rank,
                shared: Arc::clone(&shared),
            })
            .collect())
    }

    fn lock(&self) -> Result<MutexGuard<'_, State>> {
        self.shared.state.lock().map_err(|_| {
            comm_error(format!(
                "rank {}: the group's lock is poisoned (a rank panicked)",
                self.rank
            ))
        })
    }

    fn broken_error(&self, left: usize) -> Error {
        comm_error(format!(
            "rank {}: rank {left} left the group before this operation completed",
            self.rank
        ))
    }

    fn wait(&self) -> Result<()> {
        let mut st = self.lock()?;
        if let Some(left) = st.broken {
            return Err(self.broken_error(left));
        }
        let generation = st.generation;
        st.arrived += 1;
        if st.arrived == self.shared.size {
            st.arrived = 0;
            st.generation += 1;
            self.shared.turn.notify_all();
            return Ok(());
        }
        while st.generation == generation && st.broken.is_none() {
            st = self.shared.turn.wait(st).map_err(|_| {
                comm_error(format!(
                    "rank {}: the group's lock is poisoned (a rank panicked)",
                    self.rank
                ))
            })?;
        }
        match st.broken {
            Some(left) if st.generation == generation => Err(self.broken_error(left)),
            _ => Ok(()),
        }
    }

    /// Deposits `mine`, waits for all ranks, runs `read` on all slots (rank order), waits again
    /// and clears this rank's slot. `read`'s error is returned after the second wait, so that
    /// every rank goes through both.
    fn exchange<R>(
        &self,
        mine: Box<dyn Any + Send>,
        read: impl FnOnce(&mut [Slot]) -> Result<R>,
    ) -> Result<R> {
        self.lock()?.slots[self.rank] = Some(mine);
        self.wait()?;
        let result = read(&mut self.lock()?.slots);
        self.wait()?;
        self.lock()?.slots[self.rank] = None;
        result
    }

    fn reduce<T: Copy + Send + 'static>(
        &self,
        what: &str,
        values: &mut [T],
        combine: impl Fn(T, T) -> Result<T>,
    ) -> Result<()> {
        let rank = self.rank;
        let len = values.len();
        let reduced = self.exchange(Box::new(values.to_vec()), |slots| {
            let mut acc: Option<Vec<T>> = None;
            for (r, slot) in slots.iter().enumerate() {
                let v = slot
                    .as_ref()
                    .and_then(|b| b.downcast_ref::<Vec<T>>())
                    .ok_or_else(|| {
                        comm_error(format!(
                            "{what} on rank {rank}: rank {r} called another operation"
                        ))
                    })?;
                if v.len() != len {
                    return Err(comm_error(format!(
                        "{what} on rank {rank}: {len} values here, {} on rank {r}",
                        v.len()
                    )));
                }
                acc = Some(match acc {
                    None => v.clone(),
                    Some(a) => a
                        .into_iter()
                        .zip(v)
                        .map(|(a, &b)| combine(a, b))
                        .collect::<Result<Vec<T>>>()?,
                });
            }
            acc.ok_or_else(|| comm_error(format!("{what} on rank {rank}: an empty group")))
        })?;
        values.copy_from_slice(&reduced);
        Ok(())
    }
}

impl Drop for InProcess {
    fn drop(&mut self) {
        // A rank leaving marks the group broken, so that no other rank waits for it forever.
        let mut st = match self.shared.state.lock() {
            Ok(st) => st,
            Err(poisoned) => poisoned.into_inner(),
        };
        st.broken.get_or_insert(self.rank);
        self.shared.turn.notify_all();
    }
}

impl Communicator for InProcess {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.shared.size
    }

    fn all_reduce_sum_u64(&self, values: &mut [u64]) -> Result<()> {
        self.reduce("all_reduce_sum_u64", values, |a, b| {
            a.checked_add(b)
                .ok_or_else(|| comm_error("all_reduce_sum_u64: the sum overflows u64"))
        })
    }

    fn all_reduce_min_f64(&self, values: &mut [f64]) -> Result<()> {
        self.reduce("all_reduce_min_f64", values, |a, b| Ok(min_f64(a, b)))
    }

    fn all_reduce_max_f64(&self, values: &mut [f64]) -> Result<()> {
        self.reduce("all_reduce_max_f64", values, |a, b| Ok(max_f64(a, b)))
    }

    fn all_to_all<T: Plain>(&self, send: Vec<Vec<T>>) -> Result<Vec<Vec<T>>> {
        let (rank, size) = (self.rank, self.shared.size);
        self.exchange(Box::new(send), |slots| {
            // Every rank checks every slot, so that all of them fail alike.
            for (r, slot) in slots.iter().enumerate() {
                let v = slot
                    .as_ref()
                    .and_then(|b| b.downcast_ref::<Vec<Vec<T>>>())
                    .ok_or_else(|| {
                        comm_error(format!(
                            "all_to_all on rank {rank}: rank {r} called another operation or sent another type"
                        ))
                    })?;
                if v.len() != size {
                    return Err(comm_error(format!(
                        "all_to_all on rank {rank}: rank {r} gave {} send buffers for {size} ranks",
                        v.len()
                    )));
                }
            }
            let mut received = Vec::with_capacity(size);
            for slot in slots.iter_mut() {
                let v = slot
                    .as_mut()
                    .and_then(|b| b.downcast_mut::<Vec<Vec<T>>>())
                    .ok_or_else(|| comm_error(format!("all_to_all on rank {rank}: a slot changed")))?;
                received.push(std::mem::take(&mut v[rank]));
            }
            Ok(received)
        })
    }

    fn barrier(&self) -> Result<()> {
        self.wait()
    }
}

/// Runs `f` on each rank of a new in-process group of `ranks` ranks, one thread per rank, and
/// returns the results in rank order.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `ranks` for `ranks = 0`; [`Error::Communication`] naming
/// the rank whose thread panicked.
pub fn run_ranks<R, F>(ranks: usize, f: F) -> Result<Vec<R>>
where
    R: Send,
    F: Fn(InProcess) -> R + Sync,
{
    let group = InProcess::group(ranks)?;
    std::thread::scope(|scope| {
        let f = &f;
        let handles: Vec<_> = group
            .into_iter()
            .map(|comm| scope.spawn(move || f(comm)))
            .collect();
        handles
            .into_iter()
            .enumerate()
            .map(|(r, h)| {
                h.join()
                    .map_err(|_| comm_error(format!("rank {r} panicked")))
            })
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reductions_are_exact_and_the_same_on_every_rank() {
        for k in 1..=4 {
            let out = run_ranks(k, |c| {
                let r = c.rank() as u64;
                let mut s = [u64::MAX / 8 + r, r * r, 1];
                c.all_reduce_sum_u64(&mut s)?;
                let mut lo = [r as f64 - 1.5, if r.is_multiple_of(2) { 0.0 } else { -0.0 }];
                c.all_reduce_min_f64(&mut lo)?;
                let mut hi = [-(r as f64), f64::NEG_INFINITY];
                c.all_reduce_max_f64(&mut hi)?;
                c.barrier()?;
                Ok::<_, Error>((s, lo.map(f64::to_bits), hi.map(f64::to_bits)))
            })
            .unwrap();
            let kk = k as u64;
            let first = *out[0].as_ref().unwrap();
            assert_eq!(
                first.0,
                [
                    kk * (u64::MAX / 8) + kk * (kk - 1) / 2,
                    (0..kk).map(|r| r * r).sum::<u64>(),
                    kk
                ]
            );
            assert_eq!(f64::from_bits(first.1[0]), -1.5);
            assert_eq!(f64::from_bits(first.2[0]), 0.0);
            assert_eq!(f64::from_bits(first.2[1]), f64::NEG_INFINITY);
            for o in &out {
                assert_eq!(o.as_ref().unwrap(), &first, "K = {k}");
            }
        }
    }

    #[test]
    fn min_and_max_order_signed_zeros_and_ignore_nans_whatever_the_rank_order() {
        let values = [
            f64::NEG_INFINITY,
            -1.0,
            -0.0,
            0.0,
            f64::MIN_POSITIVE,
            f64::INFINITY,
            f64::NAN,
            -f64::NAN,
        ];
        for &a in &values {
            // A NaN is ignored beside a number; two NaNs give a NaN.
            for nan in [f64::NAN, -f64::NAN] {
                for r in [min_f64(a, nan), max_f64(nan, a)] {
                    if a.is_nan() {
                        assert!(r.is_nan());
                    } else {
                        assert_eq!(r.to_bits(), a.to_bits(), "{a}");
                    }
                }
            }
            for &b in &values {
                let (lo, hi) = (min_f64(a, b), max_f64(a, b));
                // Commutative on the bits, and the total order among numbers.
                assert_eq!(lo.to_bits(), min_f64(b, a).to_bits(), "{a} {b}");
                assert_eq!(hi.to_bits(), max_f64(b, a).to_bits(), "{a} {b}");
                if !a.is_nan() && !b.is_nan() {
                    let (small, large) = if a.total_cmp(&b).is_le() {
                        (a, b)
                    } else {
                        (b, a)
                    };
                    assert_eq!(lo.to_bits(), small.to_bits(), "{a} {b}");
                    assert_eq!(hi.to_bits(), large.to_bits(), "{a} {b}");
                }
                for &c in &values {
                    let l = min_f64(min_f64(a, b), c).to_bits();
                    assert_eq!(l, min_f64(a, min_f64(b, c)).to_bits(), "{a} {b} {c}");
                    let h = max_f64(max_f64(a, b), c).to_bits();
                    assert_eq!(h, max_f64(a, max_f64(b, c)).to_bits(), "{a} {b} {c}");
                }
            }
        }
        // On K ranks: −0 below +0 whichever rank holds which, a NaN ignored unless all have one.
        for k in 2..=4 {
            for zero_rank in 0..k {
                let out = run_ranks(k, |c| {
                    let r = c.rank();
                    let z = if r == zero_rank { -0.0 } else { 0.0 };
                    let mine = if r == zero_rank { f64::NAN } else { r as f64 };
                    let mut lo = [z, -z, mine, f64::NAN];
                    c.all_reduce_min_f64(&mut lo)?;
                    let mut hi = [z, -z, mine, f64::NAN];
                    c.all_reduce_max_f64(&mut hi)?;
                    Ok::<_, Error>((lo.map(f64::to_bits), hi.map(f64::to_bits)))
                })
                .unwrap();
                let smallest: f64 = if zero_rank == 0 { 1.0 } else { 0.0 };
                let largest = (if zero_rank == k - 1 { k - 2 } else { k - 1 }) as f64;
                for o in out {
                    let (lo, hi) = o.unwrap();
                    assert_eq!(lo[0], (-0.0f64).to_bits(), "K = {k}");
                    assert_eq!(lo[1], (-0.0f64).to_bits(), "K = {k}");
                    assert_eq!(hi[0], 0.0f64.to_bits(), "K = {k}");
                    assert_eq!(hi[1], 0.0f64.to_bits(), "K = {k}");
                    assert_eq!(lo[2], smallest.to_bits(), "K = {k}");
                    assert_eq!(hi[2], largest.to_bits(), "K = {k}");
                    assert!(f64::from_bits(lo[3]).is_nan() && f64::from_bits(hi[3]).is_nan());
                }
            }
        }
    }

    #[test]
    fn all_to_all_delivers_each_buffer_to_its_rank_in_rank_order() {
        for k in 1..=4 {
            let out = run_ranks(k, |c| {
                let r = c.rank();
                let send: Vec<Vec<(usize, usize)>> =
                    (0..c.size()).map(|s| vec![(r, s); r + s]).collect();
                c.all_to_all(send)
            })
            .unwrap();
            for (r, got) in out.into_iter().enumerate() {
                let got = got.unwrap();
                assert_eq!(got.len(), k);
                for (s, buf) in got.iter().enumerate() {
                    assert_eq!(buf, &vec![(s, r); s + r], "K = {k}, to {r} from {s}");
                }
            }
        }
        assert_eq!(
            SingleProcess.all_to_all(vec![vec![1u8, 2]]).unwrap(),
            vec![vec![1u8, 2]]
        );
        assert!(matches!(
            SingleProcess.all_to_all(vec![vec![1u8], vec![]]),
            Err(Error::Communication { .. })
        ));
    }

    #[test]
    fn inconsistent_calls_fail_on_every_rank() {
        // Buffers of different lengths: every rank gets the error, none hangs.
        let out = run_ranks(3, |c| {
            let mut v = vec![1u64; 1 + c.rank() % 2];
            c.all_reduce_sum_u64(&mut v)
        })
        .unwrap();
        for o in out {
            let e = o.unwrap_err().to_string();
            assert!(
                e.contains("all_reduce_sum_u64") && e.contains("values"),
                "{e}"
            );
        }
        // An overflowing sum is an error, not a wrap.
        let out = run_ranks(2, |c| c.all_reduce_sum_u64(&mut [u64::MAX])).unwrap();
        assert!(out
            .iter()
            .all(|o| o.as_ref().unwrap_err().to_string().contains("overflows")));
        // One rank sends the wrong number of buffers.
        let out = run_ranks(2, |c| {
            let n = if c.rank() == 1 { 1 } else { 2 };
            c.all_to_all(vec![vec![0u32]; n])
        })
        .unwrap();
        for o in out {
            assert!(o.unwrap_err().to_string().contains("send buffers"));
        }
        // Different operations on different ranks.
        let out = run_ranks(2, |c| {
            if c.rank() == 0 {
                c.all_reduce_sum_u64(&mut [1]).map(|_| ())
            } else {
                c.all_reduce_min_f64(&mut [1.0]).map(|_| ())
            }
        })
        .unwrap();
        for o in out {
            assert!(o.unwrap_err().to_string().contains("another operation"));
        }
    }

    #[test]
    fn a_rank_that_leaves_or_panics_breaks_the_group_instead_of_hanging() {
        let out = run_ranks(3, |c| {
            if c.rank() == 1 {
                return Ok(());
            }
            c.barrier()?;
            c.barrier()
        })
        .unwrap();
        assert!(out[1].is_ok());
        for r in [0, 2] {
            let e = out[r].as_ref().unwrap_err().to_string();
            assert!(e.contains("rank 1 left the group"), "{e}");
        }
        let out = run_ranks(2, |c| {
            if c.rank() == 0 {
                panic!("rank 0 fails");
            }
            c.barrier()
        });
        let e = out.unwrap_err().to_string();
        assert!(e.contains("rank 0 panicked"), "{e}");
        assert!(matches!(
            InProcess::group(0),
            Err(Error::InvalidParameter { name, .. }) if name == "ranks"
        ));
    }
}
