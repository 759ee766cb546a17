//! Integration tests, one binary (ripgrep style): fixtures are built in code
//! or copied real sample files under `tests/data` (never `../shared`).

mod suite;

/// A counting global allocator: per-thread live bytes and their peak, so the
/// fuzz harness can bound what a reader allocates for one input (readers are
/// single-threaded; frees on other threads only lower the count).
mod alloc_count {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    thread_local! {
        static LIVE: Cell<isize> = const { Cell::new(0) };
        static PEAK: Cell<isize> = const { Cell::new(0) };
    }

    pub struct Counting;

    fn add(n: isize) {
        // `try_with`: thread-local storage may be gone while a thread exits.
        let _ = LIVE.try_with(|l| {
            let v = l.get() + n;
            l.set(v);
            let _ = PEAK.try_with(|p| p.set(p.get().max(v)));
        });
    }

    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            add(layout.size() as isize);
            unsafe { System.alloc(layout) }
        }
        unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
            add(layout.size() as isize);
            unsafe { System.alloc_zeroed(layout) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            add(-(layout.size() as isize));
            unsafe { System.dealloc(ptr, layout) }
        }
        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            // Old and new are both held while the block moves.
            add(new_size as isize);
            let p = unsafe { System.realloc(ptr, layout, new_size) };
            add(-(layout.size() as isize));
            p
        }
    }

    #[global_allocator]
    static GLOBAL: Counting = Counting;

    /// Start a new peak from the current live bytes.
    pub fn reset_peak() {
        let live = LIVE.with(|l| l.get());
        PEAK.with(|p| p.set(live));
        BASE.with(|b| b.set(live));
    }

    /// Peak bytes above the live bytes at the last `reset_peak`.
    pub fn peak() -> usize {
        let base = BASE.with(|b| b.get());
        PEAK.with(|p| (p.get() - base).max(0) as usize)
    }

    thread_local! {
        static BASE: Cell<isize> = const { Cell::new(0) };
    }
}
