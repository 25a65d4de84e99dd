//! The ranks of an MPI job as a [`Communicator`] (cargo feature `mpi`; it links the system's MPI
//! library through the `mpi` crate).
//!
//! # The guarantees of [`comm`], over MPI
//! Section numbers are those of the MPI standard, version 3.1 (MPI Forum, 2015).
//! - **The ranks agree before the payload moves.** Every operation starts with one small
//!   `MPI_Allreduce` (§5.9.6) with `MPI_MAX` (§5.9.2) on nine `MPI_UINT64_T` (§3.2.2): the
//!   operation's code, the buffer length, the element size, a tag of the element type (a hash of
//!   its name), each beside its complement (the maximum of `!x` is `!` the minimum of `x`), and a
//!   flag of a local problem. Every rank so learns the minimum and maximum of each and decides
//!   alike: a rank that calls another operation, passes a buffer of another length, gives another
//!   number of send buffers than ranks, or exchanges another type makes the call fail with
//!   [`Error::Communication`] on every rank, and the group stays usable, since every rank then
//!   has made the same calls.
//! - **Exact sums.** `all_reduce_sum_u64` sums the low and the high 32 bits of every entry
//!   separately (one `MPI_Allreduce` with `MPI_SUM` on `2n` `MPI_UINT64_T`; neither half's sum
//!   can overflow for fewer than `2^32` ranks), and recombines them exactly: a sum above
//!   `u64::MAX` is an error on every rank, not a wrap.
//! - **Minimum and maximum with fixed bits.** Every `f64` is mapped to 64 bits whose unsigned
//!   order is the order of [`comm::min_f64`] and [`comm::max_f64`] (`f64::total_cmp` among
//!   numbers, so `−0 < +0`, a NaN at the far end), reduced with `MPI_MIN` or `MPI_MAX` on
//!   `MPI_UINT64_T` and mapped back. Integer minima and maxima do not depend on the order in which
//!   MPI combines the ranks' values (§5.9.1 promises a fixed order only for the same ranks and
//!   arguments), so the bits are the same on every rank and in every run.
//! - **All-to-all.** The ranks first exchange the element count of every buffer
//!   (`MPI_Alltoall`, §5.8), agree that no rank sends or receives more than `i32::MAX` bytes in
//!   all (the counts and displacements of `MPI_Alltoallv` are C `int`), then move the buffers'
//!   bytes with one `MPI_Alltoallv` (§5.8) of `MPI_UINT8_T`. The received bytes are copied into new
//!   buffers of the element type, which [`Plain`] makes sound.
//! - **Barrier**: `MPI_Barrier` (§5.3), after the agreement.
//!
//! # Threads and failures
//! MPI is initialized with the thread level `MPI_THREAD_FUNNELED` (§12.4.3): the process may run
//! threads (the parallel loops), but only the thread that initialized MPI calls it.
//! [`MpiCommunicator`] is neither `Send` nor `Sync`, so the compiler keeps every call on that
//! thread. MPI is finalized (`MPI_Finalize`, §8.7) when the communicator is dropped.
//!
//! A rank that stops taking part (an error on that rank alone, a crash) cannot be detected by
//! the others, which would wait in their next collective call. A rank that fails should
//! therefore call [`MpiCommunicator::abort`] (`MPI_Abort`, §8.7), which ends the whole job with
//! its error code. Errors inside the MPI library itself end the job too, under MPI's default
//! error handler `MPI_ERRORS_ARE_FATAL` (§8.3).
//!
//! Dependencies: [`comm`], [`error`](crate::error).

use std::marker::PhantomData;

use mpi::collective::SystemOperation;
use mpi::datatype::{Partition, PartitionMut};
use mpi::environment::{Threading, Universe};
use mpi::topology::SimpleCommunicator;
use mpi::traits::{Communicator as _, CommunicatorCollectives as _};
use mpi::Count;

use crate::comm::{self, Communicator, Plain};
use crate::error::{Error, Result};

/// The operations, by the code their agreement carries.
const OPERATIONS: [&str; 5] = [
    "all_reduce_sum_u64",
    "all_reduce_min_f64",
    "all_reduce_max_f64",
    "all_to_all",
    "barrier",
];
const SUM: u64 = 0;
const MIN: u64 = 1;
const MAX: u64 = 2;
const ALL_TO_ALL: u64 = 3;
const BARRIER: u64 = 4;

/// The largest byte count (and displacement) of `MPI_Alltoallv`: a C `int`.
const MAX_BYTES: usize = Count::MAX as usize;

fn comm_error(message: String) -> Error {
    Error::Communication { message }
}

/// What the ranks declared before an operation: minimum and maximum over the ranks of each
/// entry, and whether some rank found a local problem.
struct Agreement {
    operation: (u64, u64),
    len: (u64, u64),
    element_size: (u64, u64),
    type_tag: (u64, u64),
    local_problem: bool,
}

/// The ranks of an MPI job (module docs). Created once per process by
/// [`MpiCommunicator::initialize`]; MPI is finalized when it is dropped.
pub struct MpiCommunicator {
    // Declared before `universe`, so that it is dropped before MPI is finalized.
    world: SimpleCommunicator,
    rank: usize,
    size: usize,
    _universe: Universe,
    /// Neither `Send` nor `Sync`: every MPI call stays on the thread that initialized MPI.
    _funneled: PhantomData<*const ()>,
}

impl std::fmt::Debug for MpiCommunicator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MpiCommunicator")
            .field("rank", &self.rank)
            .field("size", &self.size)
            .finish()
    }
}

impl MpiCommunicator {
    /// Initializes MPI (`MPI_Init_thread`, MPI-3.1 §12.4.3) with the thread level
    /// `MPI_THREAD_FUNNELED` and returns the communicator of all the job's ranks
    /// (`MPI_COMM_WORLD`). Call it on the thread that will make every MPI call.
    ///
    /// # Errors
    /// [`Error::Communication`] if MPI was initialized already in this process (by an earlier
    /// call, whose communicator may still be alive, or by other code) or finalized already (MPI
    /// cannot be initialized twice, §8.7), or if the library provides a thread level below
    /// `MPI_THREAD_FUNNELED` (named in the message; MPI is then finalized again). A failure
    /// inside `MPI_Init_thread` ends the process, as MPI's default error handler does (§8.3).
    pub fn initialize() -> Result<MpiCommunicator> {
        if mpi::environment::is_finalized() {
            return Err(comm_error(
                "MPI initialization: MPI was finalized already in this process and cannot be \
                 initialized again"
                    .into(),
            ));
        }
        let Some((universe, provided)) =
            mpi::environment::initialize_with_threading(Threading::Funneled)
        else {
            return Err(comm_error(
                "MPI initialization: MPI is initialized already in this process (one \
                 MpiCommunicator per process)"
                    .into(),
            ));
        };
        if provided < Threading::Funneled {
            return Err(comm_error(format!(
                "MPI initialization: the MPI library provides only the thread level \
                 {provided:?} (MPI_THREAD_SINGLE), below the MPI_THREAD_FUNNELED that this \
                 program's threads need"
            )));
        }
        let world = universe.world();
        let (rank, size) = (world.rank(), world.size());
        let (Ok(rank), Ok(size)) = (usize::try_from(rank), usize::try_from(size)) else {
            return Err(comm_error(format!(
                "MPI initialization: rank {rank} of {size} ranks is not a valid rank"
            )));
        };
        Ok(MpiCommunicator {
            world,
            rank,
            size,
            _universe: universe,
            _funneled: PhantomData,
        })
    }

    /// Ends the whole job (`MPI_Abort` on `MPI_COMM_WORLD`, MPI-3.1 §8.7) with `code` as its
    /// exit status, so that a rank that fails takes every rank down instead of leaving the others
    /// waiting in their next collective call.
    pub fn abort(&self, code: i32) -> ! {
        self.world.abort(code)
    }

    /// The collective check that starts every operation (module docs): one `MPI_Allreduce` with
    /// `MPI_MAX` of each declared value and its complement.
    fn agree(
        &self,
        operation: u64,
        len: usize,
        element_size: usize,
        type_tag: u64,
        local_problem: bool,
    ) -> Result<Agreement> {
        let what = OPERATIONS[operation as usize];
        let (len, element_size) = (len as u64, element_size as u64);
        let mine = [
            operation,
            !operation,
            len,
            !len,
            element_size,
            !element_size,
            type_tag,
            !type_tag,
            u64::from(local_problem),
        ];
        let mut all = [0u64; 9];
        self.world
            .all_reduce_into(&mine[..], &mut all[..], SystemOperation::max());
        let range = |k: usize| (!all[k + 1], all[k]);
        let agreement = Agreement {
            operation: range(0),
            len: range(2),
            element_size: range(4),
            type_tag: range(6),
            local_problem: all[8] != 0,
        };
        let (lo, hi) = agreement.operation;
        if lo != hi {
            let name = |code: u64| OPERATIONS.get(code as usize).copied().unwrap_or("unknown");
            return Err(comm_error(format!(
                "{what} on rank {}: the ranks called another operation ({} and {})",
                self.rank,
                name(lo),
                name(hi)
            )));
        }
        Ok(agreement)
    }

    /// The agreement of a reduction over `len` values: the same length on every rank.
    fn agree_reduction(&self, operation: u64, len: usize) -> Result<()> {
        let a = self.agree(operation, len, 8, 0, false)?;
        if a.len.0 != a.len.1 {
            return Err(comm_error(format!(
                "{} on rank {}: {len} values here, between {} and {} on the ranks",
                OPERATIONS[operation as usize], self.rank, a.len.0, a.len.1
            )));
        }
        Ok(())
    }

    /// A minimum or maximum reduction of `values` under `key` (module docs).
    fn reduce_ordered(
        &self,
        operation: u64,
        values: &mut [f64],
        key: fn(f64) -> u64,
        op: SystemOperation,
    ) -> Result<()> {
        self.agree_reduction(operation, values.len())?;
        if values.is_empty() {
            return Ok(());
        }
        let keys: Vec<u64> = values.iter().map(|&x| key(x)).collect();
        let mut reduced = vec![0u64; keys.len()];
        self.world.all_reduce_into(&keys[..], &mut reduced[..], op);
        for (v, &k) in values.iter_mut().zip(&reduced) {
            *v = comm::from_key(k);
        }
        Ok(())
    }
}

/// A tag of `T` that is the same on every rank of a job: the FNV-1a hash of its type name.
fn type_tag<T>() -> u64 {
    std::any::type_name::<T>()
        .bytes()
        .fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        })
}

/// The bytes of `values`.
fn as_bytes<T: Plain>(values: &[T]) -> &[u8] {
    // SAFETY: `T: Plain` has no padding, so all `size_of_val(values)` bytes of the slice are
    // initialized; `u8` has alignment 1, and the byte slice borrows `values`.
    unsafe { std::slice::from_raw_parts(values.as_ptr().cast::<u8>(), size_of_val(values)) }
}

/// A buffer of `len` values of `T` copied from `bytes`, which must hold exactly their bytes.
fn from_bytes<T: Plain>(bytes: &[u8], len: usize) -> Option<Vec<T>> {
    if len.checked_mul(size_of::<T>()) != Some(bytes.len()) {
        return None;
    }
    let mut values = Vec::<T>::with_capacity(len);
    // SAFETY: the buffer has room for `len` values, `len · size_of::<T>() = bytes.len()` bytes,
    // and does not overlap `bytes`; after the copy its first `len` values are initialized, and
    // valid since every bit pattern is a valid `T` (`Plain`).
    unsafe {
        std::ptr::copy_nonoverlapping(
            bytes.as_ptr(),
            values.as_mut_ptr().cast::<u8>(),
            bytes.len(),
        );
        values.set_len(len);
    }
    Some(values)
}

/// The total of `counts` elements of `element_size` bytes, if it fits `MAX_BYTES`.
fn total_bytes(counts: impl Iterator<Item = u64>, element_size: usize) -> Option<usize> {
    counts
        .map(|c| usize::try_from(c).ok()?.checked_mul(element_size))
        .try_fold(0usize, |total, bytes| total.checked_add(bytes?))
        .filter(|&total| total <= MAX_BYTES)
}

/// Byte counts and displacements of `MPI_Alltoallv`, from element counts whose total in bytes
/// fits `MAX_BYTES` (checked before).
fn counts_and_displacements(counts: &[u64], element_size: usize) -> (Vec<Count>, Vec<Count>) {
    let bytes: Vec<Count> = counts
        .iter()
        .map(|&c| (c as usize * element_size) as Count)
        .collect();
    let displacements = bytes
        .iter()
        .scan(0, |at, &b| {
            let start = *at;
            *at += b;
            Some(start)
        })
        .collect();
    (bytes, displacements)
}

impl Communicator for MpiCommunicator {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.size
    }

    fn all_reduce_sum_u64(&self, values: &mut [u64]) -> Result<()> {
        self.agree_reduction(SUM, values.len())?;
        if values.is_empty() {
            return Ok(());
        }
        let halves: Vec<u64> = values
            .iter()
            .flat_map(|&v| [v & u64::from(u32::MAX), v >> 32])
            .collect();
        let mut sums = vec![0u64; halves.len()];
        self.world
            .all_reduce_into(&halves[..], &mut sums[..], SystemOperation::sum());
        let totals: Vec<u128> = sums
            .chunks_exact(2)
            .map(|s| (u128::from(s[1]) << 32) + u128::from(s[0]))
            .collect();
        if let Some((entry, total)) = totals
            .iter()
            .enumerate()
            .find(|&(_, &t)| t > u128::from(u64::MAX))
        {
            return Err(comm_error(format!(
                "all_reduce_sum_u64 on rank {}: the sum of entry {entry} overflows u64 ({total})",
                self.rank
            )));
        }
        for (v, &t) in values.iter_mut().zip(&totals) {
            *v = t as u64;
        }
        Ok(())
    }

    fn all_reduce_min_f64(&self, values: &mut [f64]) -> Result<()> {
        self.reduce_ordered(MIN, values, comm::min_key, SystemOperation::min())
    }

    fn all_reduce_max_f64(&self, values: &mut [f64]) -> Result<()> {
        self.reduce_ordered(MAX, values, comm::max_key, SystemOperation::max())
    }

    fn all_to_all<T: Plain>(&self, send: Vec<Vec<T>>) -> Result<Vec<Vec<T>>> {
        let (rank, size) = (self.rank, self.size);
        let element_size = size_of::<T>();
        let send_counts: Vec<u64> = send.iter().map(|b| b.len() as u64).collect();
        let send_total = total_bytes(send_counts.iter().copied(), element_size);
        let a = self.agree(
            ALL_TO_ALL,
            send.len(),
            element_size,
            type_tag::<T>(),
            send_total.is_none(),
        )?;
        if a.len != (size as u64, size as u64) {
            return Err(comm_error(format!(
                "all_to_all on rank {rank}: {} send buffers here, between {} and {} on the ranks, \
                 for {size} ranks",
                send.len(),
                a.len.0,
                a.len.1
            )));
        }
        if a.element_size.0 != a.element_size.1 || a.type_tag.0 != a.type_tag.1 {
            return Err(comm_error(format!(
                "all_to_all on rank {rank}: the ranks exchange different types (elements of {} \
                 to {} bytes; {} here)",
                a.element_size.0,
                a.element_size.1,
                std::any::type_name::<T>()
            )));
        }
        if a.local_problem {
            return Err(comm_error(format!(
                "all_to_all on rank {rank}: a rank sends more than {MAX_BYTES} bytes in all, \
                 the limit of one MPI_Alltoallv"
            )));
        }

        let mut recv_counts = vec![0u64; size];
        self.world
            .all_to_all_into(&send_counts[..], &mut recv_counts[..]);
        let recv_total = total_bytes(recv_counts.iter().copied(), element_size);
        let mut too_much = [0u64];
        self.world.all_reduce_into(
            &[u64::from(recv_total.is_none())][..],
            &mut too_much[..],
            SystemOperation::max(),
        );
        let (Some(send_total), Some(recv_total), 0) = (send_total, recv_total, too_much[0]) else {
            return Err(comm_error(format!(
                "all_to_all on rank {rank}: a rank receives more than {MAX_BYTES} bytes in all, \
                 the limit of one MPI_Alltoallv"
            )));
        };

        let mut bytes = Vec::with_capacity(send_total);
        for buffer in &send {
            bytes.extend_from_slice(as_bytes(buffer));
        }
        drop(send);
        // Never an empty buffer: the dangling address of an empty `Vec<u8>` is 1, which Open MPI
        // takes for `MPI_IN_PLACE`. The counts say what is sent; the extra byte is not.
        if bytes.is_empty() {
            bytes.push(0);
        }
        let (send_bytes, send_displacements) = counts_and_displacements(&send_counts, element_size);
        let (recv_bytes, recv_displacements) = counts_and_displacements(&recv_counts, element_size);
        let mut received = vec![0u8; recv_total.max(1)];
        {
            let outgoing = Partition::new(&bytes[..], &send_bytes[..], &send_displacements[..]);
            let mut incoming =
                PartitionMut::new(&mut received[..], &recv_bytes[..], &recv_displacements[..]);
            self.world
                .all_to_all_varcount_into(&outgoing, &mut incoming);
        }
        recv_counts
            .iter()
            .zip(recv_displacements.iter().zip(&recv_bytes))
            .enumerate()
            .map(|(from, (&count, (&start, &len)))| {
                let (start, len) = (start as usize, len as usize);
                from_bytes(&received[start..start + len], count as usize).ok_or_else(|| {
                    comm_error(format!(
                        "all_to_all on rank {rank}: {len} bytes from rank {from} do not hold \
                         {count} values of {element_size} bytes"
                    ))
                })
            })
            .collect()
    }

    fn barrier(&self) -> Result<()> {
        self.agree(BARRIER, 0, 0, 0, false)?;
        self.world.barrier();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // MPI itself is tested under mpirun by `examples/mpi_selftest.rs`; these are the pieces that
    // need no MPI.

    #[test]
    fn bytes_round_trip_and_wrong_lengths_are_refused() {
        let v: Vec<[u32; 2]> = vec![[1, u32::MAX], [7, 0]];
        let b = as_bytes(&v);
        assert_eq!(b.len(), 16);
        assert_eq!(from_bytes::<[u32; 2]>(b, 2), Some(v.clone()));
        assert_eq!(from_bytes::<[u32; 2]>(b, 1), None);
        assert_eq!(from_bytes::<[u32; 2]>(&b[..15], 2), None);
        assert_eq!(from_bytes::<u8>(&[], 0), Some(Vec::new()));
    }

    #[test]
    fn byte_totals_stop_at_the_limit_of_one_alltoallv() {
        assert_eq!(total_bytes([1u64, 2, 3].into_iter(), 8), Some(48));
        assert_eq!(
            total_bytes([MAX_BYTES as u64].into_iter(), 1),
            Some(MAX_BYTES)
        );
        assert_eq!(total_bytes([MAX_BYTES as u64, 1].into_iter(), 1), None);
        assert_eq!(total_bytes([u64::MAX].into_iter(), 8), None);
        let (c, d) = counts_and_displacements(&[2, 0, 3], 4);
        assert_eq!((c, d), (vec![8, 0, 12], vec![0, 8, 8]));
        assert_ne!(type_tag::<u64>(), type_tag::<f64>());
    }
}
