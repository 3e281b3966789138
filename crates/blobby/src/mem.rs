//! Memory for large outputs.
//!
//! A mesh of millions of triangles is written into arrays of tens or hundreds of megabytes
//! that were just allocated. With the kernel's 4 KiB pages, faulting them in (one trap, one
//! page cleared, per 4 KiB) costs a fifth to a third of an extraction's time. Linux backs
//! memory with 2 MiB pages where a program asks for them (`MADV_HUGEPAGE`, when transparent
//! huge pages are in `madvise` mode, as on most distributions): [`advise_huge_pages`] asks,
//! for arrays not yet touched.

/// Asks the kernel to back the 2 MiB-aligned part of `v` with huge pages when it is first
/// touched (Linux; elsewhere, and for arrays under 4 MiB, nothing). Contents are unchanged;
/// pages already in memory keep their size. A hint only: it cannot fail.
#[inline]
pub(crate) fn advise_huge_pages<T>(v: &mut [T]) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let bytes = std::mem::size_of_val(v);
        if bytes < 2 * HUGE {
            return;
        }
        let start = v.as_mut_ptr() as usize;
        let (lo, hi) = (start.next_multiple_of(HUGE), (start + bytes) / HUGE * HUGE);
        if hi <= lo {
            return;
        }
        // SAFETY: `[lo, hi)` lies inside `v`, memory this function borrows mutably, and is
        // aligned to 2 MiB, a multiple of every base page size. MADV_HUGEPAGE changes only
        // which page size later faults in that range use: not the contents, the mapping or
        // its protection. Its result is ignored (EINVAL where the kernel has no THP).
        #[allow(unsafe_code)]
        unsafe {
            libc::madvise(lo as *mut libc::c_void, hi - lo, libc::MADV_HUGEPAGE);
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = v;
}

#[cfg(test)]
mod tests {
    use super::advise_huge_pages;

    /// Small, empty and unaligned slices are left alone; contents never change.
    #[test]
    fn advice_keeps_contents() {
        advise_huge_pages::<u8>(&mut []);
        let mut small = vec![7u32; 1000];
        advise_huge_pages(&mut small);
        assert!(small.iter().all(|&x| x == 7));
        let mut big: Vec<u32> = (0..3_000_000).collect();
        advise_huge_pages(&mut big[1..]);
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
        advise_huge_pages(&mut v);
        for x in v.iter_mut().step_by(4096) {
            *x = 1;
        }
        let held = huge_kib();
        assert_eq!(v.iter().step_by(4096).filter(|&&x| x == 1).count(), 16384);
        // The array alone holds 31 huge pages when the advice is taken (not all of them
        // when the kernel has few free at the moment).
        assert!(held >= 16 << 10, "AnonHugePages {held} kB");
    }
}
