//! The numbers Tao & Zhou 2017 (../shared/papers, seed 002) print, for the side-by-side tables.
//! Classes are (apple, branch, leaf); Tables 5 and 7 are one-vs-rest accuracies (Eq. 4), in %.

/// Table 4: (class, correct, total, recall %, precision %, accuracy %).
pub const TABLE4: [(&str, u32, u32, f64, f64, f64); 3] = [
    ("apple", 53, 59, 89.83, 94.64, 92.30),
    ("branch", 8, 13, 61.53, 47.05, 88.03),
    ("leaf", 33, 45, 73.33, 75.00, 80.34),
];

/// Table 5 rows: per class, the accuracy under Color-FPFH, FPFH, SHOT, VFH, ESF (the paper's
/// column order; SHOT is not implemented here).
pub const TABLE5: [(&str, [f64; 5]); 3] = [
    ("apple", [92.30, 75.21, 73.50, 75.21, 86.32]),
    ("branch", [88.03, 81.20, 82.90, 78.63, 88.03]),
    ("leaf", [80.34, 68.38, 70.08, 55.56, 74.35]),
];

/// Table 6: (descriptor, feature dimension, training s, testing s) on a Core i7 3.2 GHz.
pub const TABLE6: [(&str, &str, f64, f64); 5] = [
    ("Color-FPFH", "n × 39", 452.0, 12.0),
    ("FPFH", "n × 33", 367.0, 9.0),
    ("SHOT", "n × 352", 2751.0, 114.0),
    ("VFH", "308", 175.0, 5.0),
    ("ESF", "640", 482.0, 21.0),
];

/// Table 7 rows: per class, the accuracy under GA-SVM, SVM, KNN, RF.
pub const TABLE7: [(&str, [f64; 4]); 3] = [
    ("apple", [92.30, 87.18, 80.34, 83.76]),
    ("branch", [88.03, 84.61, 90.59, 85.47]),
    ("leaf", [80.34, 75.21, 74.35, 77.78]),
];

/// Table 8: blocked-apple accuracy per descriptor, in Table 5's column order.
pub const TABLE8: [f64; 5] = [73.46, 57.38, 61.82, 42.38, 78.29];
