//! Neighbour search on kiddo (stub; see issue 2 item 5).
