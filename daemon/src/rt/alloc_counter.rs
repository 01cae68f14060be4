//! A counting global allocator with a preallocated pool for the RT thread:
//! proves that real-time steps never reach the heap.
//!
//! The daemon binary installs [`CountingAllocator`] as its
//! `#[global_allocator]`; the IK thread wraps each step in
//! [`count_allocations_in`]. Inside a step:
//!
//! - on the thread that called [`claim_rt_pool`], small allocations
//!   (<= [`POOL_BLOCK_BYTES`], alignment <= 64) are served in O(1) from a
//!   static pool of [`POOL_BLOCKS`] blocks (a bitmap, no lock, no syscall).
//!   iceoryx2 0.10 allocates one small `Arc` per loaned sample
//!   (`ChunkMutSharedState`); this is where those go;
//! - anything else goes to the system allocator and is counted in
//!   [`step_heap_allocations`], which the status publishes and the tests
//!   require to stay zero.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::{Cell, UnsafeCell};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Size of one pool block, bytes.
pub const POOL_BLOCK_BYTES: usize = 256;
/// Number of pool blocks (one bit each in a `u64` bitmap).
pub const POOL_BLOCKS: usize = 64;

#[repr(C, align(64))]
struct Pool(UnsafeCell<[[u8; POOL_BLOCK_BYTES]; POOL_BLOCKS]>);

// SAFETY: blocks are handed out only to the single owner thread (see
// `claim_rt_pool`); each block is used by one allocation at a time.
unsafe impl Sync for Pool {}

static POOL: Pool = Pool(UnsafeCell::new([[0; POOL_BLOCK_BYTES]; POOL_BLOCKS]));
static POOL_CLAIMED: AtomicBool = AtomicBool::new(false);

// SYNC: Relaxed everywhere below: the counters are statistics read by other
// threads at a low rate; no other memory is published through them.
static STEP_HEAP_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static STEP_POOL_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static POOL_FOREIGN_FREES: AtomicU64 = AtomicU64::new(0);
/// Phase and size of the newest heap allocation inside a step, packed as
/// `(phase << 56) | size_bytes`, 0 if none (see [`last_step_heap_allocation`]).
static LAST_STEP_HEAP: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static IN_STEP: Cell<bool> = const { Cell::new(false) };
    static POOL_OWNER: Cell<bool> = const { Cell::new(false) };
    /// Bit i set: block i is free. Only the owner thread touches it.
    static POOL_FREE: Cell<u64> = const { Cell::new(u64::MAX) };
    /// This thread's share of `STEP_HEAP_ALLOCATIONS` (tests run in
    /// parallel threads and each reads its own).
    static THREAD_HEAP: Cell<u64> = const { Cell::new(0) };
    /// What the step is doing now (caller-defined code, see [`set_step_phase`]).
    static STEP_PHASE: Cell<u8> = const { Cell::new(0) };
}

fn note_heap_allocation(size: usize) {
    STEP_HEAP_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    let phase = STEP_PHASE.try_with(Cell::get).unwrap_or(0);
    let size = (size as u64).min((1 << 56) - 1);
    LAST_STEP_HEAP.store((u64::from(phase) << 56) | size, Ordering::Relaxed);
    let _ = THREAD_HEAP.try_with(|c| c.set(c.get() + 1));
}

/// Forwards to [`System`], serving RT-step allocations from the pool.
pub struct CountingAllocator;

fn pool_base() -> usize {
    POOL.0.get() as usize
}

fn pool_index(ptr: *mut u8) -> Option<usize> {
    let p = ptr as usize;
    let base = pool_base();
    (p >= base && p < base + POOL_BLOCK_BYTES * POOL_BLOCKS).then(|| (p - base) / POOL_BLOCK_BYTES)
}

fn in_step() -> bool {
    // `try_with`: allocations also happen during thread teardown.
    IN_STEP.try_with(Cell::get).unwrap_or(false)
}

fn pool_alloc(layout: Layout) -> Option<*mut u8> {
    if layout.size() > POOL_BLOCK_BYTES || layout.align() > 64 {
        return None;
    }
    if !POOL_OWNER.try_with(Cell::get).unwrap_or(false) {
        return None;
    }
    POOL_FREE
        .try_with(|free| {
            let bits = free.get();
            if bits == 0 {
                return None;
            }
            let i = bits.trailing_zeros() as usize;
            free.set(bits & !(1u64 << i));
            Some((pool_base() + i * POOL_BLOCK_BYTES) as *mut u8)
        })
        .ok()
        .flatten()
}

fn pool_free(index: usize) {
    let owner = POOL_OWNER.try_with(Cell::get).unwrap_or(false);
    if owner {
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
            STEP_POOL_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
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
        if let Some(index) = pool_index(ptr) {
            if new_size <= POOL_BLOCK_BYTES {
                return ptr;
            }
            // SAFETY: `new_size` with the old alignment forms a valid layout
            // (the caller guarantees it does not overflow).
            let new_layout = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
            let new = alloc_impl(new_layout, false);
            if !new.is_null() {
                // SAFETY: both regions are valid for the copied length and disjoint.
                unsafe { core::ptr::copy_nonoverlapping(ptr, new, layout.size()) };
                pool_free(index);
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
            Some(index) => pool_free(index),
            // SAFETY: `ptr` came from `System` with `layout`.
            None => unsafe { System.dealloc(ptr, layout) },
        }
    }
}

/// Makes the calling thread the owner of the RT pool. Only one thread may
/// own it; returns false if another thread already does.
pub fn claim_rt_pool() -> bool {
    if POOL_CLAIMED
        .compare_exchange(false, true, Ordering::Relaxed, Ordering::Relaxed)
        .is_err()
    {
        return false;
    }
    POOL_OWNER.with(|o| o.set(true));
    true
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
/// attributed (reported by [`last_step_heap_allocation`]).
///
/// # Real-time
/// One thread-local write.
#[inline]
pub fn set_step_phase(phase: u8) {
    STEP_PHASE.with(|p| p.set(phase));
}

/// The phase (as passed to [`set_step_phase`]) and size in bytes of the
/// newest heap allocation made inside a step, if any.
pub fn last_step_heap_allocation() -> Option<(u8, usize)> {
    let v = LAST_STEP_HEAP.load(Ordering::Relaxed);
    (v != 0).then_some(((v >> 56) as u8, (v & ((1 << 56) - 1)) as usize))
}

/// System-allocator allocations made inside steps so far (must stay 0; only
/// meaningful when [`CountingAllocator`] is the global allocator).
pub fn step_heap_allocations() -> u64 {
    STEP_HEAP_ALLOCATIONS.load(Ordering::Relaxed)
}

/// System-allocator allocations made inside steps on the calling thread.
pub fn thread_heap_allocations() -> u64 {
    THREAD_HEAP.with(Cell::get)
}

/// Allocations inside steps served from the preallocated pool so far.
pub fn step_pool_allocations() -> u64 {
    STEP_POOL_ALLOCATIONS.load(Ordering::Relaxed)
}

/// Pool blocks freed on a thread other than the owner (leaked, counted).
pub fn pool_foreign_frees() -> u64 {
    POOL_FOREIGN_FREES.load(Ordering::Relaxed)
}

/// Pool blocks currently free on the calling thread (the owner).
pub fn pool_free_blocks() -> u32 {
    POOL_FREE.with(|f| f.get().count_ones())
}
