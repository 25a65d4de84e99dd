//! The MPI communicator's guarantees, checked on the real ranks of an MPI job, and the collective
//! tree over MPI checked against the serial tree. Run it under a launcher with any number of
//! ranks:
//!
//! ```text
//! cargo build --release -p starsph --features mpi --example mpi_selftest
//! mpirun -np 3 target/release/examples/mpi_selftest
//! ```
//!
//! Every rank checks what it received. A failed check prints a line naming it on standard error
//! and ends the whole job with exit status 1 (`MPI_Abort`); when all pass, rank 0 prints
//! `mpi_selftest: K ranks, all checks passed`.

use starsph::collective_tree::{self, TopTree};
use starsph::comm::{Communicator, SingleProcess};
use starsph::math::Vec3;
use starsph::mpi_comm::MpiCommunicator;
use starsph::tree::Tree;
use starsph::{Error, Result};

/// Reports a failed check on this rank and ends the job.
fn fail(comm: &MpiCommunicator, check: &str, detail: &str) -> ! {
    eprintln!(
        "mpi_selftest: rank {} of {}: check \"{check}\" failed: {detail}",
        comm.rank(),
        comm.size()
    );
    comm.abort(1)
}

fn ensure(comm: &MpiCommunicator, ok: bool, check: &str, detail: impl FnOnce() -> String) {
    if !ok {
        fail(comm, check, &detail());
    }
}

/// The value of an operation that must succeed.
fn must<T>(comm: &MpiCommunicator, check: &str, result: Result<T>) -> T {
    match result {
        Ok(v) => v,
        Err(e) => fail(comm, check, &format!("unexpected error: {e}")),
    }
}

/// An operation that must fail with `Error::Communication` whose message contains `expected`.
fn must_fail<T>(comm: &MpiCommunicator, check: &str, result: Result<T>, expected: &str) {
    match result {
        Err(Error::Communication { message }) if message.contains(expected) => {}
        Err(e) => fail(
            comm,
            check,
            &format!("error \"{e}\" does not contain \"{expected}\""),
        ),
        Ok(_) => fail(comm, check, "the call succeeded on this rank"),
    }
}

/// The group is still usable: a sum and a barrier give the expected result.
fn still_usable(comm: &MpiCommunicator, check: &str) {
    let mut one = [1u64];
    must(comm, check, comm.all_reduce_sum_u64(&mut one));
    ensure(comm, one[0] == comm.size() as u64, check, || {
        format!("sum of ones {} after the error", one[0])
    });
    must(comm, check, comm.barrier());
}

fn sums(comm: &MpiCommunicator) {
    let check = "exact sums";
    let (r, k) = (comm.rank() as u64, comm.size() as u64);
    let mut s = [
        u64::MAX / 8 + r,
        r * r,
        1,
        u64::from(u32::MAX),
        if r == 0 { u64::MAX - (k - 1) } else { 1 },
        0,
    ];
    must(comm, check, comm.all_reduce_sum_u64(&mut s));
    let expected = [
        k * (u64::MAX / 8) + k * (k - 1) / 2,
        (0..k).map(|q| q * q).sum::<u64>(),
        k,
        k * u64::from(u32::MAX),
        u64::MAX,
        0,
    ];
    ensure(comm, s == expected, check, || {
        format!("got {s:?}, expected {expected:?}")
    });
    let mut empty: [u64; 0] = [];
    must(comm, check, comm.all_reduce_sum_u64(&mut empty));

    let check = "an overflowing sum is an error on every rank";
    // 2^63 from two ranks (u64::MAX from the only one, which does not overflow).
    let mut big = [5, if r < 2 { 1 << 63 } else { 0 }];
    if k == 1 {
        big[1] = u64::MAX;
        must(comm, check, comm.all_reduce_sum_u64(&mut big));
        ensure(comm, big == [5, u64::MAX], check, || format!("got {big:?}"));
    } else {
        must_fail(comm, check, comm.all_reduce_sum_u64(&mut big), "overflows");
        ensure(comm, big[0] == 5, check, || {
            format!("the buffer changed on the error: {big:?}")
        });
    }
    still_usable(comm, check);
}

/// The bits of `mine` are the same on every rank (gathered by an all-to-all).
fn same_on_every_rank(comm: &MpiCommunicator, check: &str, mine: &[u64]) {
    let send = vec![mine.to_vec(); comm.size()];
    let got = must(comm, check, comm.all_to_all(send));
    for (from, bits) in got.iter().enumerate() {
        ensure(comm, bits == mine, check, || {
            format!("rank {from} has {bits:x?}, this rank {mine:x?}")
        });
    }
}

fn minima_and_maxima(comm: &MpiCommunicator) {
    let check = "minimum and maximum: signed zeros and NaN, the same bits on every rank";
    let (r, k) = (comm.rank(), comm.size());
    let parity_zero = if r % 2 == 1 { -0.0 } else { 0.0 };
    let last_zero = if r == k - 1 { -0.0 } else { 0.0 };
    let mine = if r == 0 { f64::NAN } else { r as f64 };
    let mut lo = [r as f64 - 1.5, parity_zero, mine, f64::NAN, last_zero];
    must(comm, check, comm.all_reduce_min_f64(&mut lo));
    let mut hi = [-(r as f64), parity_zero, mine, f64::NAN, -last_zero];
    must(comm, check, comm.all_reduce_max_f64(&mut hi));
    let lo_bits = lo.map(f64::to_bits);
    let hi_bits = hi.map(f64::to_bits);
    let (nan_lo, nan_hi) = if k == 1 {
        (f64::NAN, f64::NAN)
    } else {
        (1.0, (k - 1) as f64)
    };
    let expected_lo = [
        -1.5,
        if k >= 2 { -0.0 } else { 0.0 },
        nan_lo,
        f64::NAN,
        -0.0,
    ];
    // -(0.0) is -0.0: the largest of 0, -1, … is -0.0.
    let expected_hi = [-0.0, 0.0, nan_hi, f64::NAN, 0.0];
    let same = |got: &[u64; 5], expected: &[f64; 5]| {
        got.iter().zip(expected).all(|(&g, &e)| {
            let g = f64::from_bits(g);
            if e.is_nan() {
                g.is_nan()
            } else {
                g.to_bits() == e.to_bits()
            }
        })
    };
    ensure(comm, same(&lo_bits, &expected_lo), check, || {
        format!("minimum {lo:?}, expected {expected_lo:?}")
    });
    ensure(comm, same(&hi_bits, &expected_hi), check, || {
        format!("maximum {hi:?}, expected {expected_hi:?}")
    });
    let all: Vec<u64> = lo_bits.iter().chain(&hi_bits).copied().collect();
    same_on_every_rank(comm, check, &all);
}

fn mismatches(comm: &MpiCommunicator) {
    let (r, k) = (comm.rank(), comm.size());
    if k >= 2 {
        let check = "sum over buffers of different lengths fails on every rank";
        let mut v = vec![1u64; 1 + r % 2];
        must_fail(comm, check, comm.all_reduce_sum_u64(&mut v), "values");
        still_usable(comm, check);

        let check = "minimum over buffers of different lengths fails on every rank";
        let mut v = vec![1.0; if r == k - 1 { 3 } else { 2 }];
        must_fail(comm, check, comm.all_reduce_min_f64(&mut v), "values");
        still_usable(comm, check);

        let check = "different operations fail on every rank";
        let result = if r == 0 {
            comm.barrier()
        } else {
            comm.all_reduce_max_f64(&mut [1.0])
        };
        must_fail(comm, check, result, "another operation");
        still_usable(comm, check);

        let check = "an all-to-all of different element sizes fails on every rank";
        let result = if r == k - 1 {
            comm.all_to_all(vec![vec![1u32]; k]).map(|_| ())
        } else {
            comm.all_to_all(vec![vec![1u64]; k]).map(|_| ())
        };
        must_fail(comm, check, result, "different types");
        still_usable(comm, check);

        let check = "an all-to-all of different types of one size fails on every rank";
        let result = if r == 0 {
            comm.all_to_all(vec![vec![1.0f64]; k]).map(|_| ())
        } else {
            comm.all_to_all(vec![vec![1u64]; k]).map(|_| ())
        };
        must_fail(comm, check, result, "different types");
        still_usable(comm, check);
    }
    let check = "an all-to-all with a wrong number of send buffers fails on every rank";
    let n = if r == k - 1 { k + 1 } else { k };
    must_fail(
        comm,
        check,
        comm.all_to_all(vec![vec![0u8; 3]; n]),
        "send buffers",
    );
    still_usable(comm, check);
}

fn routing(comm: &MpiCommunicator) {
    let check = "all-to-all routing";
    let (r, k) = (comm.rank(), comm.size());
    let send: Vec<Vec<[u64; 3]>> = (0..k)
        .map(|s| (0..r + s).map(|j| [r as u64, s as u64, j as u64]).collect())
        .collect();
    let got = must(comm, check, comm.all_to_all(send));
    ensure(comm, got.len() == k, check, || {
        format!("{} buffers received", got.len())
    });
    for (s, buf) in got.iter().enumerate() {
        let expected: Vec<[u64; 3]> = (0..s + r).map(|j| [s as u64, r as u64, j as u64]).collect();
        ensure(comm, *buf == expected, check, || {
            format!("from rank {s}: {buf:?}, expected {expected:?}")
        });
    }
    // Larger buffers of another type: 10⁴ · (r + 1) positions to every rank.
    let send: Vec<Vec<[f64; 3]>> = (0..k)
        .map(|s| {
            (0..10_000 * (r + 1))
                .map(|j| [r as f64, s as f64, j as f64 * 0.5])
                .collect()
        })
        .collect();
    let got = must(comm, check, comm.all_to_all(send));
    for (s, buf) in got.iter().enumerate() {
        let ok = buf.len() == 10_000 * (s + 1)
            && buf
                .iter()
                .enumerate()
                .all(|(j, q)| *q == [s as f64, r as f64, j as f64 * 0.5]);
        ensure(comm, ok, check, || {
            format!("from rank {s}: {} positions, not the ones sent", buf.len())
        });
    }
}

fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64
}

/// A uniform background, a dense clump, a thin sheet (equal z) and coincident points.
fn clustered(n: usize, seed: u64) -> Vec<Vec3> {
    let mut s = seed;
    (0..n)
        .map(|i| match i % 4 {
            0 => [lcg(&mut s), lcg(&mut s), lcg(&mut s)],
            1 => [
                0.3 + 1e-3 * lcg(&mut s),
                0.3 + 1e-3 * lcg(&mut s),
                0.3 + 1e-3 * lcg(&mut s),
            ],
            2 => [lcg(&mut s), lcg(&mut s), 0.7],
            _ if i % 40 == 3 => [0.6, 0.6, 0.6],
            _ => [lcg(&mut s), lcg(&mut s), -lcg(&mut s)],
        })
        .collect()
}

/// The original indices of this rank: rank `r` draws a share `∝ (r + 1)²` at random (`mode` 0),
/// or the last rank holds all (`mode` 1); in a scrambled order.
fn my_part(n: usize, k: usize, rank: usize, mode: usize, seed: u64) -> Vec<u32> {
    let total: usize = (1..=k).map(|q| q * q).sum();
    let mut s = seed;
    let mut mine: Vec<u32> = (0..n as u32)
        .filter(|_| {
            let owner = match mode {
                0 => {
                    let mut x = lcg(&mut s) * total as f64;
                    (0..k)
                        .find(|&q| {
                            x -= ((q + 1) * (q + 1)) as f64;
                            x < 0.0
                        })
                        .unwrap_or(k - 1)
                }
                _ => k - 1,
            };
            owner == rank
        })
        .collect();
    for i in (1..mine.len()).rev() {
        let j = ((lcg(&mut s) * (i + 1) as f64) as usize).min(i);
        mine.swap(i, j);
    }
    mine
}

fn collective_tree_check(comm: &MpiCommunicator) {
    let (r, k) = (comm.rank(), comm.size());
    let n = 3000;
    let leaf = 8;
    let p = clustered(n, 17);
    let tree = must(comm, "serial tree", Tree::build_with_leaf_size(&p, leaf));
    let depth = must(comm, "tree depth", collective_tree::tree_depth(n, leaf));
    ensure(comm, depth == tree.depth(), "tree depth", || {
        format!("{depth} against the serial tree's {}", tree.depth())
    });
    let all: Vec<u32> = (0..n as u32).collect();
    for mode in [0, 1] {
        let mine = my_part(n, k, r, mode, 5 + mode as u64);
        let pos: Vec<Vec3> = mine.iter().map(|&i| p[i as usize]).collect();
        for d in [0, 1, depth / 2, depth] {
            let check = format!("collective tree, split {mode}, cut depth {d}");
            let check = check.as_str();
            let (top, subtree) = must(comm, check, TopTree::build(comm, &pos, &mine, d, leaf));
            let (single, _) = must(
                comm,
                check,
                TopTree::build(&SingleProcess, &p, &all, d, leaf),
            );
            ensure(comm, top == single, check, || {
                "the top differs from one rank's".into()
            });
            for node in 0..(1usize << d) - 1 {
                let t = top.node(node);
                let (a, b) = tree.node_range(node);
                let ok = t.is_some_and(|t| {
                    t.len == (b - a) as usize && t.bounds == tree.node_bounds(node)
                });
                ensure(comm, ok, check, || {
                    format!("node {node}: {t:?} is not the serial tree's")
                });
            }
            for ((q, &i), &s) in pos.iter().zip(&mine).zip(&subtree) {
                ensure(comm, top.subtree_of(q, i) == s as usize, check, || {
                    format!(
                        "particle {i}: subtree {s}, found from the root {}",
                        top.subtree_of(q, i)
                    )
                });
            }
            let owners = must(comm, check, collective_tree::equal_count_owners(&top, k));
            let held = must(
                comm,
                check,
                collective_tree::exchange(comm, &top, &owners, &pos, &mine, &subtree),
            );
            let first = owners.partition_point(|&o| o < r);
            let last = owners.partition_point(|&o| o <= r);
            ensure(comm, held.subtrees == (first..last), check, || {
                format!(
                    "subtrees {:?}, the owners give {first}..{last}",
                    held.subtrees
                )
            });
            for (j, s) in held.subtrees.clone().enumerate() {
                let (a, b) = tree.node_range((1 << d) - 1 + s);
                let mut serial = tree.order()[a as usize..b as usize].to_vec();
                serial.sort_unstable();
                let range = held.subtree_start[j]..held.subtree_start[j + 1];
                ensure(
                    comm,
                    held.indices[range.clone()] == serial[..],
                    check,
                    || format!("subtree {s}: not the serial tree's particles"),
                );
                ensure(
                    comm,
                    range
                        .clone()
                        .all(|t| held.positions[t] == p[held.indices[t] as usize]),
                    check,
                    || format!("subtree {s}: positions not those of the indices"),
                );
            }
            let mut count = [held.indices.len() as u64];
            must(comm, check, comm.all_reduce_sum_u64(&mut count));
            ensure(comm, count[0] == n as u64, check, || {
                format!("the ranks hold {} particles of {n}", count[0])
            });
        }
    }
}

fn main() {
    let comm = match MpiCommunicator::initialize() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("mpi_selftest: {e}");
            std::process::exit(1);
        }
    };
    must_fail(
        &comm,
        "a second initialization is refused",
        MpiCommunicator::initialize(),
        "initialized already",
    );
    sums(&comm);
    minima_and_maxima(&comm);
    mismatches(&comm);
    routing(&comm);
    collective_tree_check(&comm);
    must(&comm, "final barrier", comm.barrier());
    let (rank, size) = (comm.rank(), comm.size());
    // Dropping the communicator finalizes MPI, which cannot be initialized again.
    drop(comm);
    match MpiCommunicator::initialize() {
        Err(Error::Communication { message }) if message.contains("finalized already") => {}
        other => {
            eprintln!(
                "mpi_selftest: rank {rank} of {size}: check \"no initialization after MPI is \
                 finalized\" failed: {:?}",
                other.map(|_| ())
            );
            std::process::exit(1);
        }
    }
    if rank == 0 {
        println!("mpi_selftest: {size} ranks, all checks passed");
    }
}
