//! Pre-processing filters (stub; see issue 2 item 6).
