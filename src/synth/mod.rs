//! Synthetic orchard and turntable scans (stub; see issue 3).
