//! Allocations sized from user input, checked before they happen: a request larger than the
//! memory available (the smaller of the system's `MemAvailable` and the cgroup's remaining
//! `memory.max`) or one the allocator refuses is a [`CoreError::OutOfMemory`], never an abort of
//! the process. Linux overcommits, so a reservation that succeeds can still be killed when its
//! pages are touched: the check against available memory is what prevents that.

use crate::error::CoreError;

/// Bytes of memory this process can still use, when the system says (Linux); `None` elsewhere.
pub fn available_bytes() -> Option<u64> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok().and_then(|s| {
        let line = s.lines().find(|l| l.starts_with("MemAvailable:"))?;
        let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb.saturating_mul(1024))
    });
    let cgroup = (|| {
        let max: u64 = std::fs::read_to_string("/sys/fs/cgroup/memory.max").ok()?.trim().parse().ok()?;
        let cur: u64 = std::fs::read_to_string("/sys/fs/cgroup/memory.current").ok()?.trim().parse().ok()?;
        Some(max.saturating_sub(cur))
    })();
    match (meminfo, cgroup) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// Refuse `bytes` (exact, may exceed `usize`) for `what` when they exceed the memory available.
pub fn check(bytes: u128, what: &str) -> Result<(), CoreError> {
    let available = available_bytes();
    let limit = available.map_or(isize::MAX as u128, |a| a as u128).min(isize::MAX as u128);
    if bytes > limit {
        return Err(CoreError::out_of_memory(what, bytes, available));
    }
    Ok(())
}

/// Bytes of `count` values of `T`, exactly.
pub fn bytes_of<T>(count: usize) -> u128 {
    count as u128 * std::mem::size_of::<T>() as u128
}

/// An empty vector with room for `count` values, checked ([`check`]) and reserved fallibly.
pub fn with_capacity<T>(count: usize, what: &str) -> Result<Vec<T>, CoreError> {
    check(bytes_of::<T>(count), what)?;
    let mut v = Vec::new();
    v.try_reserve_exact(count).map_err(|_| CoreError::out_of_memory(what, bytes_of::<T>(count), available_bytes()))?;
    Ok(v)
}

/// `count` copies of `value`, checked ([`check`]) and reserved fallibly.
pub fn filled<T: Clone>(count: usize, value: T, what: &str) -> Result<Vec<T>, CoreError> {
    let mut v = with_capacity(count, what)?;
    v.resize(count, value);
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_what_cannot_fit() {
        let e = filled(usize::MAX / 8, 0.0f64, "test buffer").unwrap_err();
        match &e {
            CoreError::OutOfMemory { what, needed, .. } => {
                assert_eq!(what, "test buffer");
                assert_eq!(*needed, (usize::MAX / 8) as u128 * 8);
            }
            other => panic!("{other:?}"),
        }
        assert!(e.to_string().contains("needs"), "{e}");
        assert!(with_capacity::<u8>(1 << 62, "x").is_err());
        assert_eq!(filled(3, 7u8, "small").unwrap(), vec![7, 7, 7]);
    }

    #[test]
    fn available_memory_is_known_on_linux() {
        if cfg!(target_os = "linux") {
            assert!(available_bytes().is_some_and(|b| b > 0));
        }
    }
}
