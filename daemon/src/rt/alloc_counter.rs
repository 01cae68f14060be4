//! A counting global allocator with preallocated pools for the real-time
//! threads: proves that real-time steps never reach the heap.
//!
//! The daemon binary installs [`CountingAllocator`] as its
//! `#[global_allocator]`; the IK and task threads wrap each step in
//! [`count_allocations_in`]. Inside a step:
//!
//! - on the thread that called [`claim_rt_pool`] (the 250 Hz IK thread),
//!   small allocations (<= [`POOL_BLOCK_BYTES`], alignment <= 64) are
//!   served in O(1) from a static pool of [`POOL_BLOCKS`] blocks (a bitmap,
//!   no lock, no syscall). iceoryx2 0.10 allocates one small `Arc` per
//!   loaned sample (`ChunkMutSharedState`); this is where those go;
//! - on the thread that called [`claim_task_pool`] (the 50 Hz task
//!   thread), allocations up to [`TASK_POOL_BLOCK_BYTES`] are served the
//!   same way from a second static pool of [`TASK_POOL_BLOCKS`] blocks.
//!   clarabel 0.11 re-creates one timer map per QP solve (its
//!   `InnerTimer::reset` drops the "IP iteration" sub-timer map, the next
//!   `timeit!` allocates its table, 404 bytes measured in
//!   tests/task_step_alloc.rs); this is where those go;
//! - anything else goes to the system allocator and is counted: on the
//!   task-pool owner in [`task_step_heap_allocations`], on every other
//!   thread in [`step_heap_allocations`] (the IK figure the status
//!   publishes). Both must stay zero.
//!
//! A thread owns at most one pool. Each pool's free bitmap is touched only
//! by its owner thread (thread-local), so neither pool needs an atomic
//! read-modify-write on the hot path.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::{Cell, UnsafeCell};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Size of one RT (IK) pool block, bytes.
pub const POOL_BLOCK_BYTES: usize = 256;
/// Number of RT pool blocks (one bit each in a `u64` bitmap).
pub const POOL_BLOCKS: usize = 64;
/// Size of one task pool block, bytes (clarabel's timer map is 404).
pub const TASK_POOL_BLOCK_BYTES: usize = 1024;
/// Number of task pool blocks (one bit each in a `u64` bitmap).
pub const TASK_POOL_BLOCKS: usize = 64;
/// Largest alignment a pool block serves (blocks are 64-aligned).
const POOL_ALIGN: usize = 64;

#[repr(C, align(64))]
struct Pool<const BLOCK: usize, const N: usize>(UnsafeCell<[[u8; BLOCK]; N]>);

// SAFETY: blocks are handed out only to the single owner thread of each
// pool (see `claim_rt_pool`, `claim_task_pool`); each block is used by one
// allocation at a time.
unsafe impl<const BLOCK: usize, const N: usize> Sync for Pool<BLOCK, N> {}

static RT_POOL: Pool<POOL_BLOCK_BYTES, POOL_BLOCKS> =
    Pool(UnsafeCell::new([[0; POOL_BLOCK_BYTES]; POOL_BLOCKS]));
static TASK_POOL: Pool<TASK_POOL_BLOCK_BYTES, TASK_POOL_BLOCKS> = Pool(UnsafeCell::new(
    [[0; TASK_POOL_BLOCK_BYTES]; TASK_POOL_BLOCKS],
));

// SYNC: Relaxed: the claim flags only make the claims exclusive; no other
// memory is published through them (each pool's state is thread-local to
// its owner).
static RT_POOL_CLAIMED: AtomicBool = AtomicBool::new(false);
static TASK_POOL_CLAIMED: AtomicBool = AtomicBool::new(false);

// SYNC: Relaxed everywhere below: the counters are statistics read by other
// threads at a low rate; no other memory is published through them.
static STEP_HEAP_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static STEP_POOL_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static TASK_STEP_HEAP_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static TASK_STEP_POOL_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static POOL_FOREIGN_FREES: AtomicU64 = AtomicU64::new(0);
/// Phase and size of the newest heap allocation inside a step (task-pool
/// owner excluded), packed as `(phase << 56) | size_bytes`, 0 if none (see
/// [`last_step_heap_allocation`]).
static LAST_STEP_HEAP: AtomicU64 = AtomicU64::new(0);
/// The same for the task-pool owner ([`last_task_step_heap_allocation`]).
static LAST_TASK_STEP_HEAP: AtomicU64 = AtomicU64::new(0);

/// Which pool, if any, the thread owns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    None,
    Rt,
    Task,
}

thread_local! {
    static IN_STEP: Cell<bool> = const { Cell::new(false) };
    static ROLE: Cell<Role> = const { Cell::new(Role::None) };
    /// Bit i set: block i of the owned pool is free. Only the owner touches it.
    static POOL_FREE: Cell<u64> = const { Cell::new(u64::MAX) };
    /// Fewest free blocks of the owned pool seen since the claim.
    static POOL_MIN_FREE: Cell<u32> = const { Cell::new(64) };
    /// This thread's heap allocations inside steps (tests run in parallel
    /// threads and each reads its own).
    static THREAD_HEAP: Cell<u64> = const { Cell::new(0) };
    /// What the step is doing now (caller-defined code, see [`set_step_phase`]).
    static STEP_PHASE: Cell<u8> = const { Cell::new(0) };
}

fn role() -> Role {
    // `try_with`: allocations also happen during thread teardown.
    ROLE.try_with(Cell::get).unwrap_or(Role::None)
}

fn pack_last(size: usize) -> u64 {
    let phase = STEP_PHASE.try_with(Cell::get).unwrap_or(0);
    let size = (size as u64).min((1 << 56) - 1);
    (u64::from(phase) << 56) | size
}

fn note_heap_allocation(size: usize) {
    if role() == Role::Task {
        TASK_STEP_HEAP_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        LAST_TASK_STEP_HEAP.store(pack_last(size), Ordering::Relaxed);
    } else {
        STEP_HEAP_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        LAST_STEP_HEAP.store(pack_last(size), Ordering::Relaxed);
    }
    let _ = THREAD_HEAP.try_with(|c| c.set(c.get() + 1));
}

fn unpack_last(v: u64) -> Option<(u8, usize)> {
    (v != 0).then_some(((v >> 56) as u8, (v & ((1 << 56) - 1)) as usize))
}

/// Forwards to [`System`], serving RT-step allocations from the pools.
pub struct CountingAllocator;

/// Base address, block size and block count of a role's pool.
fn pool_of(role: Role) -> Option<(usize, usize, usize)> {
    match role {
        Role::None => None,
        Role::Rt => Some((RT_POOL.0.get() as usize, POOL_BLOCK_BYTES, POOL_BLOCKS)),
        Role::Task => Some((
            TASK_POOL.0.get() as usize,
            TASK_POOL_BLOCK_BYTES,
            TASK_POOL_BLOCKS,
        )),
    }
}

/// The pool a pointer belongs to, its block index and the block size.
fn pool_index(ptr: *mut u8) -> Option<(Role, usize, usize)> {
    let p = ptr as usize;
    for role in [Role::Rt, Role::Task] {
        let (base, block, blocks) = pool_of(role)?;
        if p >= base && p < base + block * blocks {
            return Some((role, (p - base) / block, block));
        }
    }
    None
}

fn in_step() -> bool {
    // `try_with`: allocations also happen during thread teardown.
    IN_STEP.try_with(Cell::get).unwrap_or(false)
}

fn pool_alloc(layout: Layout) -> Option<*mut u8> {
    let (base, block, _) = pool_of(role())?;
    if layout.size() > block || layout.align() > POOL_ALIGN {
        return None;
    }
    POOL_FREE
        .try_with(|free| {
            let bits = free.get();
            if bits == 0 {
                return None;
            }
            let i = bits.trailing_zeros() as usize;
            let left = bits & !(1u64 << i);
            free.set(left);
            let _ = POOL_MIN_FREE.try_with(|m| m.set(m.get().min(left.count_ones())));
            Some((base + i * block) as *mut u8)
        })
        .ok()
        .flatten()
}

fn pool_free(owner: Role, index: usize) {
    if role() == owner {
        let _ = POOL_FREE.try_with(|free| free.set(free.get() | (1u64 << index)));
    } else {
        // Freed on another thread: leak the block rather than race on the
        // owner's bitmap. Counted; never seen in practice.
        POOL_FOREIGN_FREES.fetch_add(1, Ordering::Relaxed);
    }
}

fn alloc_impl(layout: Layout, zeroed: bool) -> *mut u8 {
    if in_step() {
        if let Some(p) = pool_alloc(layout) {
            let counter = if role() == Role::Task {
                &TASK_STEP_POOL_ALLOCATIONS
            } else {
                &STEP_POOL_ALLOCATIONS
            };
            counter.fetch_add(1, Ordering::Relaxed);
            if zeroed {
                // SAFETY: `p` points to a free block of at least layout.size() bytes.
                unsafe { core::ptr::write_bytes(p, 0, layout.size()) };
            }
            return p;
        }
        note_heap_allocation(layout.size());
    }
    // SAFETY: forwarded with the caller's (valid, non-zero-size) layout.
    unsafe {
        if zeroed {
            System.alloc_zeroed(layout)
        } else {
            System.alloc(layout)
        }
    }
}

// SAFETY: pool blocks are disjoint, aligned to 64 and at least as large as
// every layout they serve; everything else is forwarded to `System`.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        alloc_impl(layout, false)
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        alloc_impl(layout, true)
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if let Some((owner, index, block)) = pool_index(ptr) {
            if new_size <= block {
                return ptr;
            }
            // SAFETY: `new_size` with the old alignment forms a valid layout
            // (the caller guarantees it does not overflow).
            let new_layout = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
            let new = alloc_impl(new_layout, false);
            if !new.is_null() {
                // SAFETY: both regions are valid for the copied length and disjoint.
                unsafe { core::ptr::copy_nonoverlapping(ptr, new, layout.size()) };
                pool_free(owner, index);
            }
            return new;
        }
        if in_step() {
            note_heap_allocation(new_size);
        }
        // SAFETY: `ptr` came from `System` with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        match pool_index(ptr) {
            Some((owner, index, _)) => pool_free(owner, index),
            // SAFETY: `ptr` came from `System` with `layout`.
            None => unsafe { System.dealloc(ptr, layout) },
        }
    }
}

/// Makes the calling thread the owner of `pool` (flag `claimed`).
fn claim(pool: Role, claimed: &AtomicBool, blocks: usize) -> bool {
    if role() != Role::None {
        return false;
    }
    if claimed
        .compare_exchange(false, true, Ordering::Relaxed, Ordering::Relaxed)
        .is_err()
    {
        return false;
    }
    ROLE.with(|r| r.set(pool));
    POOL_FREE.with(|f| f.set(u64::MAX));
    POOL_MIN_FREE.with(|m| m.set(blocks as u32));
    true
}

/// Makes the calling thread the owner of the RT (IK) pool. Only one thread
/// may own it; returns false if another thread already does (or this one
/// owns the task pool).
pub fn claim_rt_pool() -> bool {
    claim(Role::Rt, &RT_POOL_CLAIMED, POOL_BLOCKS)
}

/// Makes the calling thread the owner of the task pool: its step
/// allocations up to [`TASK_POOL_BLOCK_BYTES`] are served from it and its
/// heap allocations are counted apart, in [`task_step_heap_allocations`].
/// Only one thread may own it; returns false if another thread already
/// does (or this one owns the RT pool).
pub fn claim_task_pool() -> bool {
    claim(Role::Task, &TASK_POOL_CLAIMED, TASK_POOL_BLOCKS)
}

/// Runs `f` as a real-time step: allocations are pooled or counted.
///
/// # Real-time
/// Two thread-local writes around `f`.
#[inline]
pub fn count_allocations_in<R>(f: impl FnOnce() -> R) -> R {
    IN_STEP.with(|s| s.set(true));
    let r = f();
    IN_STEP.with(|s| s.set(false));
    r
}

/// Marks what the current step is doing, so that a heap allocation can be
/// attributed (reported by [`last_step_heap_allocation`] and
/// [`last_task_step_heap_allocation`]).
///
/// # Real-time
/// One thread-local write.
#[inline]
pub fn set_step_phase(phase: u8) {
    STEP_PHASE.with(|p| p.set(phase));
}

/// The phase (as passed to [`set_step_phase`]) and size in bytes of the
/// newest heap allocation made inside a step on any thread but the
/// task-pool owner, if any.
pub fn last_step_heap_allocation() -> Option<(u8, usize)> {
    unpack_last(LAST_STEP_HEAP.load(Ordering::Relaxed))
}

/// The same as [`last_step_heap_allocation`] for the task-pool owner.
pub fn last_task_step_heap_allocation() -> Option<(u8, usize)> {
    unpack_last(LAST_TASK_STEP_HEAP.load(Ordering::Relaxed))
}

/// System-allocator allocations made inside steps so far on every thread
/// but the task-pool owner (must stay 0; only meaningful when
/// [`CountingAllocator`] is the global allocator).
pub fn step_heap_allocations() -> u64 {
    STEP_HEAP_ALLOCATIONS.load(Ordering::Relaxed)
}

/// System-allocator allocations made inside steps so far on the task-pool
/// owner thread (must stay 0).
pub fn task_step_heap_allocations() -> u64 {
    TASK_STEP_HEAP_ALLOCATIONS.load(Ordering::Relaxed)
}

/// System-allocator allocations made inside steps on the calling thread.
pub fn thread_heap_allocations() -> u64 {
    THREAD_HEAP.with(Cell::get)
}

/// Allocations inside steps served from the RT pool so far.
pub fn step_pool_allocations() -> u64 {
    STEP_POOL_ALLOCATIONS.load(Ordering::Relaxed)
}

/// Allocations inside steps served from the task pool so far.
pub fn task_step_pool_allocations() -> u64 {
    TASK_STEP_POOL_ALLOCATIONS.load(Ordering::Relaxed)
}

/// Pool blocks freed on a thread other than their pool's owner (leaked,
/// counted).
pub fn pool_foreign_frees() -> u64 {
    POOL_FOREIGN_FREES.load(Ordering::Relaxed)
}

/// Blocks currently free in the pool the calling thread owns (all of a
/// pool's blocks on a thread that owns none).
pub fn pool_free_blocks() -> u32 {
    POOL_FREE.with(|f| f.get().count_ones())
}

/// Fewest free blocks of the calling thread's pool since its claim (the
/// high-water mark of its use).
pub fn pool_min_free_blocks() -> u32 {
    POOL_MIN_FREE.with(Cell::get)
}
