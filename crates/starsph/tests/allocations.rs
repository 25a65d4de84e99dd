//! Per-step allocations of a run: once the step's buffers have grown (after the first two steps),
//! a step must allocate nothing proportional to N.
//!
//! A counting global allocator (wrapping [`System`]) records, while enabled, the bytes allocated
//! and the largest single allocation (fresh or grown by `realloc`) on every thread, rayon's
//! workers included. The tests of this file take a lock so that only one of them counts at a time,
//! and the harness's own threads allocate nothing while a measured step runs.
//!
//! Each scenario runs steps 1 and 2 (buffers grow), then measures steps 3 and 4 for N and 2N
//! particles: the largest single allocation must be below N · 8 / 4 bytes (a quarter of one f64
//! column of the smaller run) and must not grow with N.
//!
//! Set `STARSPH_ALLOC_TRACE=1` to print a backtrace of every allocation of at least that size.
//!
//! Every per-step buffer is kept from step to step: the step's own columns and halo
//! (`Simulation`'s scratch), the tree (rebuilt in place), the h solve's workspace, the pair loop's
//! tree-order columns and outputs (`pairs::Workspace`, through the `_in` forms of the hydro passes)
//! and gravity's tree and buffers (`gravity::GravityWorkspace`).
//!
//! Bounded, N-independent allocations that remain (below the bound): the per-chunk scratch of
//! `Tree::par_for_each_leaf` (candidate lists of at most `LEAF_LIST_LIMIT` particles in the h
//! solve and the hydro passes), and gravity's interaction lists (`interact::cells_f32`,
//! `near_f32`). [`halo_and_h_solve_reuse_their_buffers`] checks the parts this crate's step owns.

use starsph::boundary::{PeriodicBox, Smoothing};
use starsph::eos::IdealGas;
use starsph::gravity::GravityOptions;
use starsph::halo::{MarginStart, Neighbours};
use starsph::hydro::Viscosity;
use starsph::kernel::KernelChoice;
use starsph::math::Aabb;
use starsph::params::SmoothingMode;
use starsph::particles::Particles;
use starsph::setup::random::{uniform_random, Xoshiro256PlusPlus};
use starsph::setup::spherical::polytrope_n1;
use starsph::simulation::{Physics, Simulation};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

struct Counting;

static ENABLED: AtomicBool = AtomicBool::new(false);
static BYTES: AtomicUsize = AtomicUsize::new(0);
static LARGEST: AtomicUsize = AtomicUsize::new(0);
/// Allocations at least this large get a backtrace printed (with `STARSPH_ALLOC_TRACE`).
static TRACE_FROM: AtomicUsize = AtomicUsize::new(usize::MAX);
static SERIAL: Mutex<()> = Mutex::new(());

thread_local! {
    /// Set while this thread prints a backtrace (whose own allocations are not counted).
    static IN_TRACE: Cell<bool> = const { Cell::new(false) };
}

impl Counting {
    fn record(size: usize) {
        if !ENABLED.load(Ordering::Relaxed) || IN_TRACE.with(Cell::get) {
            return;
        }
        BYTES.fetch_add(size, Ordering::Relaxed);
        LARGEST.fetch_max(size, Ordering::Relaxed);
        if size >= TRACE_FROM.load(Ordering::Relaxed) {
            IN_TRACE.with(|t| t.set(true));
            eprintln!(
                "allocation of {size} bytes:\n{}",
                std::backtrace::Backtrace::force_capture()
            );
            IN_TRACE.with(|t| t.set(false));
        }
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        Self::record(layout.size());
        System.alloc(layout)
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        Self::record(layout.size());
        System.alloc_zeroed(layout)
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > layout.size() {
            Self::record(new_size);
        }
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Bytes allocated and the largest single allocation of calls 3 and 4 of `step`.
fn steady_allocations(bound: usize, mut step: impl FnMut()) -> (usize, usize) {
    for _ in 0..2 {
        step();
    }
    if std::env::var_os("STARSPH_ALLOC_TRACE").is_some() {
        TRACE_FROM.store(bound, Ordering::Relaxed);
    }
    BYTES.store(0, Ordering::Relaxed);
    LARGEST.store(0, Ordering::Relaxed);
    for _ in 0..2 {
        ENABLED.store(true, Ordering::SeqCst);
        step();
        ENABLED.store(false, Ordering::SeqCst);
    }
    TRACE_FROM.store(usize::MAX, Ordering::Relaxed);
    (
        BYTES.load(Ordering::Relaxed),
        LARGEST.load(Ordering::Relaxed),
    )
}

/// Bytes allocated and the largest single allocation of steps 3 and 4 of `sim`.
fn steady_steps(sim: &mut Simulation, bound: usize) -> (usize, usize) {
    steady_allocations(bound, || {
        let dt = sim.allowed_dt();
        // A failed step must not leave the counter on.
        let r = sim.advance(dt);
        ENABLED.store(false, Ordering::SeqCst);
        r.unwrap();
    })
}

fn physics(boundary: Option<PeriodicBox>, gravity: bool) -> Physics {
    Physics::new(
        KernelChoice::M4,
        Box::new(IdealGas::new(5.0 / 3.0).unwrap()),
        40,
    )
    .with_smoothing(SmoothingMode::Exact)
    .with_viscosity(Viscosity::default())
    .with_boundary(boundary)
    .with_time_step_factors(0.3, 0.3)
    .with_gravity(gravity.then(GravityOptions::default))
}

/// Checks the steady calls of `run(make(N))` and `run(make(2N))`.
fn check<T>(
    label: &str,
    n: usize,
    make: impl Fn(usize) -> T,
    run: impl Fn(&mut T, usize) -> (usize, usize),
) {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let bound = n * 8 / 4;
    let mut peaks = Vec::new();
    for count in [n, 2 * n] {
        let mut state = make(count);
        let (bytes, largest) = run(&mut state, bound);
        println!(
            "{label}, N = {count}: steps 3–4 allocated {bytes} bytes, largest single allocation \
             {largest} bytes (bound {bound})"
        );
        peaks.push(largest);
    }
    assert!(
        peaks.iter().all(|&p| p < bound),
        "{label}: largest allocation of a steady step {peaks:?} not below {bound} bytes"
    );
    assert!(
        peaks[1] <= peaks[0] + peaks[0] / 2,
        "{label}: the largest allocation grows with N: {peaks:?}"
    );
}

fn open_star(count: usize) -> Simulation {
    // Two n = 1 polytropes side by side with self-gravity (open boundaries).
    let one = polytrope_n1(count / 2, 5).unwrap();
    let mut p = Particles::zeroed(2 * one.len());
    for (i, k) in (0..p.len()).map(|i| (i, i % one.len())) {
        let dx = if i < one.len() { -1.5 } else { 1.5 };
        let x = one.position[k];
        p.position[i] = [x[0] + dx, x[1], x[2]];
        p.mass[i] = 0.5 * one.mass[k];
        p.internal_energy[i] = 0.1;
    }
    Simulation::new(physics(None, true), p).unwrap()
}

fn periodic_tube(count: usize) -> Simulation {
    // A Sod-like tube: uniform random particles in a box periodic in every axis, moving toward
    // x = 0.5 from both sides, hot on the left.
    let bounds = Aabb {
        lo: [0.0; 3],
        hi: [1.0, 0.2, 0.2],
    };
    let mut p = uniform_random(count, bounds, 0.04, 7).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(8);
    for i in 0..p.len() {
        let left = p.position[i][0] < 0.5;
        p.velocity[i] = [
            if left { 0.3 } else { -0.3 },
            0.01 * (rng.uniform_f64() - 0.5),
            0.0,
        ];
        p.internal_energy[i] = if left { 2.5 } else { 2.0 };
    }
    let bx = PeriodicBox::from_aabb(&bounds, [true; 3]).unwrap();
    Simulation::new(physics(Some(bx), false), p).unwrap()
}

/// Particles of the smaller run: a column of f64 is 160 kB, the bound 40 kB, above the largest
/// N-independent scratch (about 20 kB).
const N: usize = 20_000;

#[test]
fn steady_open_steps_with_gravity_allocate_nothing_proportional_to_n() {
    check("open, two stars with gravity", N, open_star, steady_steps);
}

#[test]
fn steady_periodic_steps_allocate_nothing_proportional_to_n() {
    check("periodic tube", N, periodic_tube, steady_steps);
}

/// What a step of this crate's own (halo, tree, h solve) does, for moving particles.
struct HaloState {
    neighbours: Neighbours,
    sim: Simulation,
    h: Vec<f64>,
    jitter: f64,
}

fn halo_state(sim: Simulation) -> HaloState {
    let h = sim.particles.smoothing_length.clone();
    HaloState {
        neighbours: Neighbours::default(),
        sim,
        h,
        jitter: 0.0,
    }
}

fn halo_steps(state: &mut HaloState, bound: usize) -> (usize, usize) {
    steady_allocations(bound, || {
        let HaloState {
            neighbours,
            sim,
            h,
            jitter,
        } = state;
        // Move the particles a little (wrapped into the box), as a step does.
        *jitter += 1e-4;
        for (i, x) in sim.particles.position.iter_mut().enumerate() {
            x[0] += *jitter * ((i % 7) as f64 - 3.0) * 0.01;
            if let Some(b) = &sim.physics.boundary {
                b.wrap(x);
            }
        }
        h.truncate(sim.particles.len());
        let h_max = h.iter().copied().fold(0.0, f64::max);
        let r = neighbours.build(
            sim.physics.boundary.as_ref(),
            &sim.particles.position,
            Smoothing::Neighbours(sim.physics.neighbours),
            MarginStart::PreviousMax(h_max),
            true,
            2.0,
            h,
        );
        ENABLED.store(false, Ordering::SeqCst);
        assert_eq!(r.unwrap().halo.own_count(), sim.particles.len());
    })
}

#[test]
fn halo_and_h_solve_reuse_their_buffers() {
    check(
        "halo + tree + h solve, open",
        N,
        |n| halo_state(open_star(n)),
        halo_steps,
    );
    check(
        "halo + tree + h solve, periodic",
        N,
        |n| halo_state(periodic_tube(n)),
        halo_steps,
    );
}
