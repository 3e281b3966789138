//! Memory for large outputs.
//!
//! A mesh of millions of triangles is written into arrays of tens or hundreds of megabytes
//! that were just allocated. With the kernel's 4 KiB pages, faulting them in (one trap, one
//! page cleared, per 4 KiB) costs a fifth to a third of an extraction's time. Linux backs
//! memory with 2 MiB pages where a program asks for them (`MADV_HUGEPAGE`, when transparent
//! huge pages are in `madvise` mode, as on most distributions): [`advise_huge_pages`] asks,
//! for arrays not yet touched.
//!
//! Except in a virtual machine whose kernel reports free memory to the host (a virtio
//! balloon with free page reporting, as Firecracker and QEMU offer): the host takes reported
//! 2 MiB blocks back, and the first touch of a huge page made of one faults in the host, about
//! ten times the cost of clearing it. On this project's machine (Firecracker) huge pages
//! often came from such blocks and 4 KiB pages never seemed to (they are served from smaller
//! free blocks first, which are not reported): with the advice, a new process's extraction was
//! bimodal and a first run after some idle seconds slow, without it stable. So there the
//! advice is not given ([`huge_pages_pay`]); docs/PERFORMANCE.md has the figures.

use std::mem::MaybeUninit;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Makes `vec` the concatenation of parts of `sizes` elements, which `write` fills in place
/// (in any order, in parallel) through the [`Part`]s it is given, without the vector being
/// zeroed first: its memory is taken as the allocator gives it (where a `vec![0; n]` would
/// clear memory used before, in one thread) and its capacity kept (extracting again into the
/// same mesh). Huge pages are asked for first ([`advise_huge_pages`]). Every element a part
/// leaves unwritten is `T::default()` (a cancelled extraction); `vec`'s old contents are
/// dropped. Returns what `write` returns.
pub(crate) fn fill_in_parts<T: Copy + Default, R>(
    vec: &mut Vec<T>,
    sizes: &[usize],
    write: impl FnOnce(Vec<Part<'_, T>>) -> R,
) -> R {
    let mapped = Mapped::of(vec);
    vec.clear();
    fill_in_parts_after(vec, mapped, sizes, write)
}

/// [`fill_in_parts`] after the vector's present elements, which are kept (not cleared or
/// moved): the parts follow them, and the vector's length is theirs plus the parts'. Where
/// `mapped` still describes the vector's memory, the parts' slots inside it are not mapped
/// again ([`Part::prefault`]).
pub(crate) fn fill_in_parts_after<T: Copy + Default, R>(
    vec: &mut Vec<T>,
    mapped: Mapped,
    sizes: &[usize],
    write: impl FnOnce(Vec<Part<'_, T>>) -> R,
) -> R {
    let len: usize = sizes.iter().sum();
    let kept = vec.len();
    vec.reserve_exact(len);
    // Elements from the start whose memory is mapped: the kept ones, and the recorded
    // prefix where the vector was not moved.
    let mut mapped = mapped.elements(vec).max(kept) - kept;
    advise_huge_pages(&mut vec.spare_capacity_mut()[..len]);
    let written: Vec<AtomicUsize> = sizes.iter().map(|_| AtomicUsize::new(0)).collect();
    let out = {
        let mut rest = &mut vec.spare_capacity_mut()[..len];
        let mut parts = Vec::with_capacity(sizes.len());
        for (&n, done) in sizes.iter().zip(&written) {
            let (slots, after) = std::mem::take(&mut rest).split_at_mut(n);
            rest = after;
            parts.push(Part {
                slots,
                mapped: mapped.min(n),
                init: 0,
                done,
            });
            mapped = mapped.saturating_sub(n);
        }
        // (The parts borrow `vec` only for this call: `R` cannot hold them.)
        write(parts)
    };
    let slots = &mut vec.spare_capacity_mut()[..len];
    let mut at = 0;
    for (&n, done) in sizes.iter().zip(&written) {
        // A part records its written prefix when dropped; one leaked counts as none.
        let init = done.load(Ordering::Acquire).min(n);
        for s in &mut slots[at + init..at + n] {
            s.write(T::default());
        }
        at += n;
    }
    // SAFETY: the capacity is at least `kept + len` (reserved above) and every element below
    // it is initialised: those below `kept` were already, and of the `len` after them each
    // part's slots `[0, init)` were written by `Part::set`, which only writes a slot at most
    // its count of written slots and so keeps `[0, init)` written, and the remaining
    // `[init, n)` were just written with `T::default()`. The parts are gone: they borrowed
    // `vec` for the call to `write` only.
    unsafe {
        vec.set_len(kept + len);
    }
    out
}

/// One part of a vector being filled by [`fill_in_parts`]: slots written in order, each
/// again as often as wanted (a slot may be written ahead of time and overwritten).
pub(crate) struct Part<'a, T> {
    slots: &'a mut [MaybeUninit<T>],
    /// Slots `[0, mapped)` lie in memory known to be mapped.
    mapped: usize,
    /// Slots `[0, init)` are written.
    init: usize,
    /// Where `init` is left when the part is dropped.
    done: &'a AtomicUsize,
}

impl<T: Copy> Part<'_, T> {
    /// The part's number of slots.
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.slots.len()
    }

    /// Writes slot `i`. Panics unless `i < len()` and every slot before `i` is written.
    #[inline]
    pub(crate) fn set(&mut self, i: usize, v: T) {
        assert!(i <= self.init, "slot {i} written before slot {}", self.init);
        self.slots[i].write(v);
        if i == self.init {
            self.init += 1;
        }
    }

    /// Writes slots `at..at + n` with `value(0)`, ..., `value(n - 1)` (one check for all).
    /// Panics unless every slot before `at` is written and `at + n <= len()`.
    #[inline]
    pub(crate) fn set_run(&mut self, at: usize, n: usize, mut value: impl FnMut(usize) -> T) {
        assert!(
            at <= self.init,
            "slot {at} written before slot {}",
            self.init
        );
        for (q, s) in self.slots[at..at + n].iter_mut().enumerate() {
            s.write(value(q));
        }
        self.init = self.init.max(at + n);
    }

    /// Asks the kernel to map, in one call, the memory pages lying wholly inside the part
    /// that are not mapped yet (Linux: `MADV_POPULATE_WRITE`), in place of a trap per page at
    /// its first write; slots known to be mapped (memory the vector held written before it
    /// was filled again) are skipped, the kernel walking those pages for nothing. A hint
    /// only: contents are unchanged, and it cannot fail.
    #[inline]
    pub(crate) fn prefault(&mut self) {
        prefault(&mut self.slots[self.mapped..]);
    }

    /// The number of slots written: all of `[0, written())`.
    #[cfg(test)]
    pub(crate) fn written(&self) -> usize {
        self.init
    }
}

impl<T> Drop for Part<'_, T> {
    fn drop(&mut self) {
        self.done.store(self.init, Ordering::Release);
    }
}

/// Makes `vec` the concatenation of windows written in place (in parallel, through the
/// [`Window`]s `write` is given), each from its start on: one of exactly `sizes[i]` elements
/// for each size, then an open one with the rest of the vector's capacity (reserved by the
/// caller, at least `sizes`' sum), past which it spills into a vector of its own, appended
/// after. Where `mapped` still describes the vector's memory, the windows' slots inside it
/// are not mapped again ([`Window::map_ahead`]). Returns what `write` returns and whether
/// every sized window was written to its size exactly, no more and no less (where not, the
/// slots it left are `T::default()`, the elements it spilled are lost).
pub(crate) fn fill_windows<T: Copy + Default, R>(
    vec: &mut Vec<T>,
    mapped: Mapped,
    sizes: &[usize],
    write: impl FnOnce(Vec<Window<'_, T>>) -> R,
) -> (R, bool) {
    let mut mapped = mapped.elements(vec);
    vec.clear();
    let exact: usize = sizes.iter().sum();
    vec.reserve_exact(exact);
    advise_huge_pages(vec.spare_capacity_mut());
    let n = sizes.len() + 1;
    let done: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(0)).collect();
    let spill: Vec<Mutex<Vec<T>>> = (0..n).map(|_| Mutex::new(Vec::new())).collect();
    let out = {
        let mut rest = vec.spare_capacity_mut();
        let open = rest.len() - exact;
        let mut windows = Vec::with_capacity(n);
        let mut base = 0;
        for (q, &size) in sizes.iter().chain([&open]).enumerate() {
            let (slots, after) = std::mem::take(&mut rest).split_at_mut(size);
            rest = after;
            windows.push(Window {
                slots,
                base,
                len: 0,
                over: Vec::new(),
                mapped: mapped.min(size),
                done: &done[q],
                spill: &spill[q],
            });
            mapped = mapped.saturating_sub(size);
            base += size;
        }
        // (The windows borrow `vec` only for this call: `R` cannot hold them.)
        write(windows)
    };
    let slots = vec.spare_capacity_mut();
    let mut at = 0;
    let mut exactly = true;
    for (q, &size) in sizes.iter().enumerate() {
        let written = done[q].load(Ordering::Acquire);
        exactly &= written == size;
        for s in &mut slots[at + written.min(size)..at + size] {
            s.write(T::default());
        }
        at += size;
    }
    let open = slots.len() - at;
    let written = done[n - 1].load(Ordering::Acquire).min(open);
    // SAFETY: the capacity is at least `at + open` (the slots split above), and every element
    // below `at + written` is initialised: a window writes its slots only from its count of
    // written elements on (`Window::push`, `Window::push_first`), so its slots `[0, count)`
    // are written; the sized windows' slots past their counts were just written with
    // `T::default()`, and the open window's count is at most its slots. The windows are gone:
    // they borrowed `vec` for the call to `write` only.
    unsafe {
        vec.set_len(at + written);
    }
    let over = std::mem::take(&mut *spill[n - 1].lock().unwrap_or_else(|e| e.into_inner()));
    vec.extend_from_slice(&over);
    for s in &spill[..n - 1] {
        exactly &= s.lock().is_ok_and(|s| s.is_empty());
    }
    (out, exactly)
}

/// One window of a vector being filled by [`fill_windows`]: elements pushed in order, into
/// its slots while they last, then into a vector of its own.
pub(crate) struct Window<'a, T> {
    slots: &'a mut [MaybeUninit<T>],
    /// The vector's index of the window's first element.
    base: usize,
    /// Elements pushed: all of slots `[0, len)` where within them, the rest in `over`.
    len: usize,
    over: Vec<T>,
    /// Slots `[0, mapped)` lie in memory known to be mapped.
    mapped: usize,
    /// Where `len` and `over` are left when the window is dropped.
    done: &'a AtomicUsize,
    spill: &'a Mutex<Vec<T>>,
}

impl<T: Copy> Window<'_, T> {
    /// The elements pushed.
    #[inline]
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// The vector's index of the next element pushed.
    #[inline]
    pub(crate) fn end(&self) -> usize {
        self.base + self.len
    }

    /// Pushes `v`.
    #[inline(always)]
    pub(crate) fn push(&mut self, v: T) {
        if let Some(s) = self.slots.get_mut(self.len) {
            s.write(v);
        } else {
            self.over.push(v);
        }
        self.len += 1;
    }

    /// Pushes `vals[..n]` (`n <= vals.len()`): where `vals.len()` slots are free, by copying
    /// all of `vals` (those past `n` are overwritten by the next pushes, or left past the
    /// end), one check for all.
    #[inline(always)]
    pub(crate) fn push_first(&mut self, vals: &[T], n: usize) {
        debug_assert!(n <= vals.len());
        let at = self.len;
        if let Some(s) = self.slots.get_mut(at..at + vals.len()) {
            s.write_copy_of_slice(vals);
            self.len = at + n;
        } else {
            for &v in &vals[..n] {
                self.push(v);
            }
        }
    }

    /// Maps the window's memory ahead of its end ([`prefault`]), in place of a trap per 4 KiB
    /// page as it is pushed onto: call between pushes.
    #[inline]
    pub(crate) fn map_ahead(&mut self) {
        let window = MAP_AHEAD / std::mem::size_of::<T>().max(1);
        if self.len + window <= self.mapped {
            return;
        }
        let from = self.mapped.max(self.len).min(self.slots.len());
        let to = (from + 2 * window).min(self.slots.len());
        if from < to {
            prefault(&mut self.slots[from..to]);
        }
        self.mapped = to.max(self.len);
    }
}

impl<T> Drop for Window<'_, T> {
    fn drop(&mut self) {
        self.done.store(self.len, Ordering::Release);
        if !self.over.is_empty() {
            let mut s = self.spill.lock().unwrap_or_else(|e| e.into_inner());
            std::mem::swap(&mut *s, &mut self.over);
        }
    }
}

/// Asks the kernel to map, in one call, the 4 KiB pages wholly inside `v` that are not mapped
/// yet (Linux: `MADV_POPULATE_WRITE`; slices under 64 KiB are left alone), in place of a trap
/// per page at their first writes: for memory about to be written through. A hint only:
/// contents are unchanged, and it cannot fail.
#[inline]
pub(crate) fn prefault<T>(v: &mut [T]) {
    #[cfg(target_os = "linux")]
    populate_write(v);
    #[cfg(not(target_os = "linux"))]
    let _ = v;
}

/// Where a vector's memory is known to be mapped: its elements, written, as they were when
/// it was recorded (before the vector is cleared to be filled again). Valid while the vector
/// keeps its allocation; [`Mapped::elements`] checks that it does.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Mapped {
    at: usize,
    len: usize,
}

impl Mapped {
    /// `vec`'s memory as it is now: its first `vec.len()` elements are mapped.
    pub(crate) fn of<T>(vec: &[T]) -> Mapped {
        Mapped {
            at: vec.as_ptr() as usize,
            len: vec.len(),
        }
    }

    /// How many elements from the start of `vec` are known to be mapped: the recorded
    /// length where `vec` still holds the allocation recorded, else none.
    pub(crate) fn elements<T>(self, vec: &Vec<T>) -> usize {
        if vec.as_ptr() as usize == self.at {
            self.len.min(vec.capacity())
        } else {
            0
        }
    }
}

/// Bytes a [`Window`] maps ahead of its end at a time.
const MAP_AHEAD: usize = 64 << 10;

/// Asks the kernel to back the 2 MiB-aligned part of `v` with huge pages when it is first
/// touched, where they pay ([`huge_pages_pay`]; Linux only). Contents are unchanged; pages
/// already in memory keep their size. A hint only: it cannot fail.
#[inline]
pub(crate) fn advise_huge_pages<T>(v: &mut [T]) {
    #[cfg(target_os = "linux")]
    if huge_pages_pay() {
        madvise_huge(v);
    }
    #[cfg(not(target_os = "linux"))]
    let _ = v;
}

/// The advice itself, unconditionally (arrays under 4 MiB excepted).
#[cfg(target_os = "linux")]
fn madvise_huge<T>(v: &mut [T]) {
    const HUGE: usize = 2 << 20;
    advise_within(v, HUGE, 2 * HUGE, Advice::HugePages);
}

/// `MADV_POPULATE_WRITE` on the 4 KiB pages wholly inside `v` (slices under 64 KiB left
/// alone).
#[cfg(target_os = "linux")]
fn populate_write<T>(v: &mut [T]) {
    const PAGE: usize = 4096;
    advise_within(v, PAGE, 16 * PAGE, Advice::PopulateWrite);
}

/// The two pieces of advice given, neither of which changes memory's contents.
#[cfg(target_os = "linux")]
enum Advice {
    /// `MADV_HUGEPAGE`: later faults in the range use huge pages.
    HugePages,
    /// `MADV_POPULATE_WRITE`: the range's pages are mapped now, as write faults would map them.
    PopulateWrite,
}

/// Gives `advice` for the part of `v` aligned to `align` (a power of two, a multiple of
/// 4 KiB), unless `v` is under `min_bytes`. A hint: the result is ignored.
#[cfg(target_os = "linux")]
fn advise_within<T>(v: &mut [T], align: usize, min_bytes: usize, advice: Advice) {
    let bytes = std::mem::size_of_val(v);
    if bytes < min_bytes {
        return;
    }
    let start = v.as_mut_ptr() as usize;
    let (lo, hi) = (
        start.next_multiple_of(align),
        (start + bytes) / align * align,
    );
    if hi <= lo {
        return;
    }
    let flag = match advice {
        Advice::HugePages => libc::MADV_HUGEPAGE,
        Advice::PopulateWrite => libc::MADV_POPULATE_WRITE,
    };
    // SAFETY: `[lo, hi)` lies inside `v`, memory this function borrows mutably, and is
    // aligned to `align`, a multiple of 4 KiB, the base page size on the targets this is built
    // for (x86-64, and arm64 with 4 KiB pages; a larger base page makes the call fail,
    // harmlessly). Neither piece of advice changes the range's contents, mapping or
    // protection: MADV_HUGEPAGE only which page size later faults use, MADV_POPULATE_WRITE
    // maps the pages now as write faults would (pages already mapped are left alone). The
    // result is ignored (EINVAL where the kernel has no THP, or before Linux 5.14).
    unsafe {
        libc::madvise(lo as *mut libc::c_void, hi - lo, flag);
    }
}

/// Whether huge pages are worth asking for: not where free memory is reported to a host
/// (decided once per process).
#[cfg(target_os = "linux")]
fn huge_pages_pay() -> bool {
    static PAY: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *PAY.get_or_init(|| !reports_free_pages(std::path::Path::new("/sys/bus/virtio/devices")))
}

/// Whether a virtio balloon under `devices` (the sysfs directory of virtio devices) has
/// negotiated free page reporting: device type 5, feature bit 5
/// (`VIRTIO_BALLOON_F_PAGE_REPORTING`; sysfs writes the features as a string of bits, bit 0
/// first). Unreadable entries count as no.
#[cfg(target_os = "linux")]
fn reports_free_pages(devices: &std::path::Path) -> bool {
    const BALLOON: &str = "0x0005";
    const PAGE_REPORTING: usize = 5;
    let Ok(entries) = std::fs::read_dir(devices) else {
        return false;
    };
    entries.flatten().any(|e| {
        let read = |name: &str| std::fs::read_to_string(e.path().join(name)).unwrap_or_default();
        read("device").trim() == BALLOON
            && read("features").as_bytes().get(PAGE_REPORTING) == Some(&b'1')
    })
}

#[cfg(test)]
mod tests {
    use super::{advise_huge_pages, fill_in_parts};
    use rayon::prelude::*;

    /// Parts written in parallel, in runs and slot by slot, land in order; slots a part
    /// leaves unwritten are the default; the vector's old contents go and its memory is used
    /// again when large enough.
    #[test]
    fn parts_fill_the_vector() {
        let mut v: Vec<u64> = vec![9; 100];
        let before = v.as_ptr();
        let sizes = [3, 0, 5, 2, 4];
        let r = fill_in_parts(&mut v, &sizes, |parts| {
            parts
                .into_par_iter()
                .enumerate()
                .map(|(p, mut part)| {
                    let n = part.len();
                    match p {
                        // Half written: the rest stays default.
                        3 => part.set(0, 30),
                        // A run, then one slot written again.
                        4 => {
                            part.set_run(0, 4, |q| 40 + q as u64);
                            part.set(2, 49);
                        }
                        _ => (0..n).for_each(|q| part.set(q, 10 * p as u64 + q as u64)),
                    }
                    part.written()
                })
                .sum::<usize>()
        });
        assert_eq!(r, 3 + 5 + 1 + 4);
        assert_eq!(v, [0, 1, 2, 20, 21, 22, 23, 24, 30, 0, 40, 41, 49, 43]);
        assert_eq!(v.as_ptr(), before);
        // Nothing at all, and a leaked part.
        fill_in_parts(&mut v, &[], |_| ());
        assert!(v.is_empty());
        fill_in_parts(&mut v, &[2, 1], |mut parts| {
            parts[0].set(0, 5);
            parts[1].set(0, 6);
            std::mem::forget(parts.remove(0));
        });
        assert_eq!(v, [0, 0, 6]);
    }

    /// Mapping a part's pages ahead of its writes changes nothing: not what it holds, not
    /// what is written after.
    #[test]
    fn prefaulted_parts_keep_their_contents() {
        let mut v: Vec<u32> = Vec::new();
        let sizes = [300_000, 5, 700_001];
        fill_in_parts(&mut v, &sizes, |parts| {
            parts.into_par_iter().enumerate().for_each(|(p, mut part)| {
                part.prefault();
                let n = part.len();
                part.set_run(0, n / 2, |q| (p * 1_000_000 + q) as u32);
                part.prefault();
                part.set_run(n / 2, n - n / 2, |q| (p * 1_000_000 + n / 2 + q) as u32);
            })
        });
        let mut at = 0;
        for (p, &n) in sizes.iter().enumerate() {
            assert!(
                (0..n).all(|q| v[at + q] == (p * 1_000_000 + q) as u32),
                "part {p}"
            );
            at += n;
        }
    }

    /// A vector filled again in its own memory: the parts' slots inside what it held before
    /// are known mapped (not mapped again), those past it are not; a vector moved to new
    /// memory has nothing known mapped but what it keeps.
    #[test]
    fn parts_know_what_was_written_before() {
        let mut v: Vec<u32> = (0..100).collect();
        v.reserve(1000);
        let mapped = super::Mapped::of(&v);
        v.truncate(10);
        let known = super::fill_in_parts_after(&mut v, mapped, &[50, 30, 40], |parts| {
            parts
                .into_iter()
                .map(|mut p| {
                    let n = p.len();
                    p.set_run(0, n, |q| q as u32);
                    p.mapped
                })
                .collect::<Vec<_>>()
        });
        // Elements 10..60, 60..90 and 90..130 against the 100 held before.
        assert_eq!(known, [50, 30, 10]);
        let mut w: Vec<u32> = (0..100).collect();
        let mapped = super::Mapped::of(&w);
        w.shrink_to_fit();
        let mut moved: Vec<u32> = Vec::with_capacity(200);
        moved.extend_from_slice(&w[..20]);
        assert_eq!(mapped.elements(&moved), 0);
        let known = super::fill_in_parts_after(&mut moved, mapped, &[5, 5], |parts| {
            parts.iter().map(|p| p.mapped).collect::<Vec<_>>()
        });
        assert_eq!(known, [0, 0]);
        assert_eq!(mapped.elements(&w), 100);
    }

    /// Parts filled after a vector's present elements leave those alone, in place.
    #[test]
    fn parts_after_keep_what_is_there() {
        let mut v: Vec<u32> = (0..1000).collect();
        v.reserve(10_000);
        let before = v.as_ptr();
        super::fill_in_parts_after(&mut v, super::Mapped::default(), &[3, 2, 5000], |parts| {
            parts.into_par_iter().enumerate().for_each(|(p, mut part)| {
                // The middle part is left unwritten: zeros.
                if p != 1 {
                    let n = part.len();
                    part.set_run(0, n, |q| (p * 10_000 + q) as u32);
                }
            })
        });
        assert_eq!(v.as_ptr(), before);
        assert_eq!(v.len(), 1000 + 5005);
        assert!((0..1000).all(|i| v[i] == i as u32));
        assert_eq!(&v[1000..1005], &[0, 1, 2, 0, 0]);
        assert!((0..5000).all(|q| v[1005 + q] == (20_000 + q) as u32));
    }

    /// Windows of exact sizes and an open one, filled in parallel, make one vector in order;
    /// the open one's elements past the capacity follow; a sized window written short or
    /// long is reported, its vector still whole.
    #[test]
    fn windows_make_one_vector() {
        use super::{Mapped, fill_windows};
        use rayon::prelude::*;
        for (room, capacity) in [(0usize, 0usize), (3, 100), (5000, 20_000)] {
            let mut v: Vec<u32> = Vec::with_capacity(capacity);
            v.extend(0..capacity.min(7) as u32);
            let sizes = [1000usize, 0, 2500];
            let total = 1000 + 2500 + room;
            let mapped = Mapped::of(&v);
            let ((), exact) = fill_windows(&mut v, mapped, &sizes, |windows| {
                windows.into_par_iter().enumerate().for_each(|(q, mut w)| {
                    let (from, n) = [(0, 1000), (1000, 0), (1000, 2500), (3500, room)][q];
                    let mut i = 0;
                    while i < n {
                        w.map_ahead();
                        if i + 4 <= n && i % 3 == 0 {
                            let x = (from + i) as u32;
                            w.push_first(&[x, x + 1, x + 2, 77], 3);
                            i += 3;
                        } else {
                            w.push((from + i) as u32);
                            i += 1;
                        }
                        assert_eq!(w.end(), from + i);
                    }
                })
            });
            assert!(exact);
            assert_eq!(v.len(), total);
            assert!(v.iter().enumerate().all(|(i, &x)| x == i as u32), "{room}");
        }
        // Short and long sized windows.
        for (n, want) in [(9usize, false), (10, true), (11, false)] {
            let mut v: Vec<u32> = Vec::new();
            let ((), exact) = fill_windows(&mut v, Mapped::default(), &[10], |mut w| {
                for i in 0..n {
                    w[0].push(i as u32);
                }
                w[1].push(99);
            });
            assert_eq!(exact, want, "{n}");
            let mut expect: Vec<u32> = (0..n.min(10) as u32).collect();
            expect.resize(10, 0);
            expect.push(99);
            assert_eq!(v, expect);
        }
    }

    /// A slot cannot be written before the slots ahead of it.
    #[test]
    #[should_panic(expected = "slot 2 written before slot 0")]
    fn parts_are_written_in_order() {
        let mut v: Vec<u32> = Vec::new();
        fill_in_parts(&mut v, &[4], |mut parts| parts[0].set(2, 1));
    }

    /// Small, empty and unaligned slices are left alone; contents never change, with the
    /// advice given or not.
    #[test]
    fn advice_keeps_contents() {
        fn advise<T>(v: &mut [T]) {
            advise_huge_pages(v);
            #[cfg(target_os = "linux")]
            super::madvise_huge(v);
        }
        advise::<u8>(&mut []);
        let mut small = vec![7u32; 1000];
        advise(&mut small);
        assert!(small.iter().all(|&x| x == 7));
        let mut big: Vec<u32> = (0..3_000_000).collect();
        advise(&mut big[1..]);
        assert!(big.iter().enumerate().all(|(i, &x)| x == i as u32));
    }

    /// Where the kernel gives huge pages on request, an advised array gets them.
    #[cfg(target_os = "linux")]
    #[test]
    fn advised_array_gets_huge_pages() {
        let mode = std::fs::read_to_string("/sys/kernel/mm/transparent_hugepage/enabled")
            .unwrap_or_default();
        if !mode.contains("[madvise]") {
            return; // "always" gives them unasked, "never" not at all
        }
        let huge_kib = || -> u64 {
            let smaps = std::fs::read_to_string("/proc/self/smaps_rollup").unwrap_or_default();
            smaps
                .lines()
                .find_map(|l| l.strip_prefix("AnonHugePages:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
                .unwrap_or(0)
        };
        let mut v = vec![0u8; 64 << 20];
        super::madvise_huge(&mut v);
        for x in v.iter_mut().step_by(4096) {
            *x = 1;
        }
        let held = huge_kib();
        assert_eq!(v.iter().step_by(4096).filter(|&&x| x == 1).count(), 16384);
        // The array alone holds 31 huge pages when the advice is taken (not all of them
        // when the kernel has few free at the moment).
        assert!(held >= 16 << 10, "AnonHugePages {held} kB");
    }

    /// A balloon with page reporting is recognised by its type and feature bit, in a sysfs
    /// tree written here; other devices, other bits and missing files are not.
    #[cfg(target_os = "linux")]
    #[test]
    fn page_reporting_balloon_is_recognised() {
        use super::reports_free_pages;
        let root = std::env::temp_dir().join(format!("blobby-virtio-{}", std::process::id()));
        let dev = |name: &str, device: &str, features: &str| {
            let d = root.join(name);
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join("device"), format!("{device}\n")).unwrap();
            std::fs::write(d.join("features"), format!("{features}\n")).unwrap();
        };
        assert!(!reports_free_pages(&root), "no directory");
        // A block device with bit 5 set, a balloon without it.
        dev("virtio0", "0x0002", "0010011001");
        dev("virtio1", "0x0005", "0110001000");
        assert!(!reports_free_pages(&root));
        std::fs::create_dir_all(root.join("virtio2")).unwrap(); // no files
        assert!(!reports_free_pages(&root));
        dev("virtio3", "0x0005", "0110010100");
        assert!(reports_free_pages(&root));
        std::fs::remove_dir_all(&root).unwrap();
    }
}
