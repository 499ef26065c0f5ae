//! PCA normals (stub; see issue 2 item 6).
