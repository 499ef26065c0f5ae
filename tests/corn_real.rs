//! Leaf vs stem on the real maize scans (issue 6 item 4), a faster run of the experiment's own
//! code (`experiments/corn.rs`): fewer training points and every 4th test point. Trained and
//! tested on different plants. Skips when ../shared is absent.

mod common;

#[path = "../experiments/corn.rs"]
#[allow(dead_code)]
mod corn;

#[test]
fn stem_identification_holds_on_every_plant() {
    let Some(shared) = common::shared_dir("stem_identification_holds_on_every_plant") else {
        return;
    };
    let dir = corn::corn_dir(&shared);
    for name in corn::TRAIN_PLANTS.iter().chain(&corn::TEST_PLANTS) {
        let p = corn::load_plant(&dir, name).unwrap_or_else(|e| panic!("{e}"));
        let stems = p.stem.iter().filter(|&&s| s).count();
        assert!(
            stems > 0 && stems < p.stem.len() / 2,
            "{name}: {stems} stem points"
        );
    }
}

#[test]
fn leaf_vs_stem_across_plants() {
    let Some(shared) = common::shared_dir("leaf_vs_stem_across_plants") else {
        return;
    };
    let params = corn::CornParams {
        train_points_per_plant: 300,
        test_stride: 4,
        ..corn::CornParams::default()
    };
    let r = corn::run(&corn::corn_dir(&shared), &params).unwrap_or_else(|e| panic!("{e}"));
    for (a, b) in r.train.iter().zip(&r.test) {
        assert_ne!(a.0, b.0);
    }
    let cf = &r.variants[0];
    let rep = cf.confusion.report();
    eprintln!(
        "Color-FPFH: accuracy {} ({:.4}), stem recall {:.4}, precision {:.4}, AP stem {:.4}, AP leaf {:.4}",
        rep.overall_accuracy,
        rep.overall_accuracy.value(),
        rep.per_class[1].recall.value(),
        rep.per_class[1].precision.value(),
        cf.ap[0],
        cf.ap[1]
    );
    // Chance levels: AP stem ≈ stem share (~0.12). With balanced class weights the first run
    // here gave AP stem 0.316, stem recall 0.763, precision 0.270, accuracy 0.734 (below the
    // 0.885 of calling everything leaf: the weights trade accuracy for stem recall) and AP leaf
    // 0.969. The bars below are chance-based and sit under those figures; this is a weak result,
    // reported as such in experiments/results/corn.md.
    let stem_share = cf.truth.iter().filter(|&&t| t == 1).count() as f64 / cf.truth.len() as f64;
    assert!(
        cf.ap[0] > 2.0 * stem_share,
        "AP stem {} vs share {stem_share}",
        cf.ap[0]
    );
    assert!(
        rep.per_class[1].recall.value() > 0.5,
        "stem recall {}",
        rep.per_class[1].recall.value()
    );
    assert!(cf.ap[1] > 0.95, "AP leaf {}", cf.ap[1]);
}
