//! Fruit location on a whole scan (issue 7): which points are apple — by the classifier
//! ([`FruitMethod::Model`], the pipeline of [`super::predict`]) or by Mai et al.'s R−G colour
//! threshold ([`FruitMethod::ColorThreshold`]) — then Euclidean clusters of those points, every
//! sphere in every cluster, fruits split across clusters merged ([`crate::fruit::locate`]).
//! On the model path a second pass, on by default ([`FruitOptions::recall`],
//! [`super::fruit_points`]), adds the apples the classifier missed: spheres fitted to the
//! unexplained points of the scan's own fruit colour (learned from the classifier's apple and
//! leaf points), each kept only when the scan around it confirms it. On the first 8 scenes of
//! the fruits experiment (`--scenes 8`, with and without `--no-recall`) it raised recognition
//! from 77.1 % to 88.7 % of the apples at 0.8–2 m, with false positives at 12.2 % of the
//! spheres (11.0 % without it).
//!
//! Between the two passes, a **size-consistency step** ([`FruitOptions::size`],
//! [`super::fruit_size`]) refits every first-pass sphere larger than 1.2 × the scan's typical
//! fruit radius (the median of its well-seen fruits) with the radius bounded by 1.1 × it
//! ([`SizeParams::refit_ratio`]; 1.2 before session 14): such a sphere is
//! usually an apple fitted together with a leaf or a neighbouring apple, its centre pushed
//! behind the apple. The typical radius also bounds the recall pass's small-apple step
//! ([`super::fruit_points::SmallParams`]). A scan with fewer than 5 well-seen fruits (a single
//! apple, a sparse view) has no typical radius, and both steps leave it as it is. On the first
//! 8 scenes of the fruits experiment (`--scenes 8`, with and without `--no-size`) the two
//! raised recognition from 88.7 % to 91.0 % of the apples at 0.8–2 m, false positives 12.2 %
//! → 11.6 % of the spheres; their settings were chosen on scenes 0–3 of seeds 0 and 1000
//! (scenes 0–3: 166 → 172 found; scenes 4–7, held out: 179 → 182).
//!
//! With a typical radius and no cultivar prior given, the first pass is fitted again with the
//! **scan's own size prior** ([`FruitOptions::scan_prior`]): a Gaussian prior on each radius of
//! mean the typical radius and standard deviation 3.5 % of it (a cultivar's caliper spread is
//! about 5 %, Fuji: 4.0 / 85.5 mm). On a partial view the centre depth and the radius are nearly
//! one unknown (c_z + r ≈ the front surface), so a prior on the radius also steadies the centre.
//! First 4 scenes of the fruits experiment, with 5 % and with `--no-scan-prior`: front-lit
//! radius error 2.21 → 1.35 mm, position 4.56 → 3.99 mm, 172 → 174 of 185 apples found; seed
//! 1000's first 4 scenes: radius 2.52 → 1.40 mm, position 4.79 → 4.23 mm front-lit, 149 → 151
//! of 160 found. The 3.5 % was chosen (session 14) among 2.5, 3.5 and 5 % on seeds 1000 and 2000
//! (8 scenes each, with the support refit): mean radius error more than 50 % occluded 1.72 →
//! 1.53 / 1.50 → 1.39 mm, back-lit position 2.86 → 2.68 / 3.00 → 2.93 mm, false positives
//! 19 → 14 / 14 → 12, one more apple found on each; 2.5 % was no better. A prior narrower than
//! the cultivar's spread pulls the radius of an unusually large or small apple towards the
//! typical one; the gain says the scan's fits are less certain than the prior on their own.
//!
//! The scan-prior pass refines the first pass's candidates again ([`fit_scan_fruits`],
//! [`crate::fruit::refine_candidates_from`]) instead of running RANSAC and the line-of-sight
//! test a second time: the search does not depend on the size prior, so the fruits are the
//! same as with a second full pass (the fruits tables of seeds 0 and 1000, 4 scenes each, came
//! out identical). Its fits start from the first pass's (same candidate), and the first pass is
//! then a pilot whose fits use at most 250 points each (a fixed stride; every point still
//! classified as inlier or not, so the typical radius sees the same counts); without a typical
//! radius the first pass is refined again on all the points. On the orchard view of `cargo
//! bench --bench sphere -- orchard`, with the Levenberg–Marquardt refits of `fruit::ray_fit`,
//! the two passes' fits take 3.5 (sphere) and 7.4 (spheroid) evaluations of their residuals
//! per fit, against 7.4 and 11.8 before, the pilot's on at most 250 points. On `cargo run
//! --release --example fruits -- --scenes 4 --seed S --min-points 30 --breakdown-scenes 0
//! --model models/default.json`, with the
//! Levenberg–Marquardt refits of `fruit::ray_fit` (seeds 0 / 1000, before → after): found
//! 175 → 173 / 151 → 153 of 185 / 160, false positives 10 → 10 / 10 → 10, front-lit position
//! 3.98 → 3.55 / 4.28 → 3.88 mm, radius 1.35 → 1.24 / 1.42 → 1.37 mm. On the 191 693-point
//! orchard view of `cargo bench --bench sphere -- orchard` (54 fruits), every apple fitted
//! took 61.0–63.4 ms CPU against 107.9–108.9 ms for the code before, measured in turn under a
//! load of 3.8–6.9 on 2 cores (criterion 54.7–60.6 against 106.1–111.4 ms).
//!
//! Last, on the model path, the **support refit** ([`FruitOptions::support`],
//! [`super::fruit_support`]) refits every fruit without the inliers another fruit explains
//! better and the leaf-coloured ones: a few foreign points beyond a fruit's limb made its
//! sphere larger and pushed its centre back. On `cargo run --release --example fruits --
//! --scenes 8 --seed S --min-points 30 --breakdown-scenes 0 --model models/default.json`
//! (with and without `--no-support`; seeds 1000 / 2000, apples at 0.8–2 m) the mean position
//! error went 3.22 → 3.05 / 3.20 → 2.92 mm front-lit, 3.13 → 2.86 / 3.16 → 3.00 mm back-lit,
//! 4.20 → 3.95 / 4.26 → 4.23 mm more than 50 % occluded, the radius error 1.19 → 1.16 /
//! 1.15 → 1.02 mm front-lit; the same apples found and the same false positives (measured
//! with the scan prior at 5 % and the size step's refit bound at 1.2, before those changed).
//! [`FruitScene::origins`] says which stage produced each fruit.
//!
//! The three changes of session 14 (the support refit, the scan prior's 3.5 % and the size
//! step's refit bound 1.1, [`SizeParams::refit_ratio`]) were chosen on seeds 1000 and 2000 and
//! then measured once on held-out seeds 8000 / 9000 (8 scenes each, the same binary, all three
//! off → on with `--no-support --scan-prior-sd 0.05 --size-refit-ratio 1.2`): apples found at
//! 0.8–2 m 428 → 429 / 401 → 401, false positives 23 → 21 / 14 → 11, mean position front-lit
//! 3.49 → 3.21 / 3.20 → 3.02 mm, back-lit 3.04 → 2.80 / 3.42 → 3.14 mm, occluded < 50 % 2.49 →
//! 2.22 / 2.62 → 2.38 mm, > 50 % 4.43 → 4.16 / 4.56 → 4.33 mm; radius 1.27 → 1.10 / 1.19 →
//! 1.07, 1.24 → 1.08 / 1.31 → 1.12, 1.04 → 0.89 / 1.07 → 0.91, 1.57 → 1.38 / 1.59 → 1.41 mm.
//! The support refit alone (`--no-support` → on): position front-lit 3.37 → 3.21 / 3.18 →
//! 3.02 mm, > 50 % 4.30 → 4.16 / 4.48 → 4.33 mm, the same apples found and false positives.
//!
//! Session 15 added the support refit's **own-point recovery** ([`SupportParams::recover`],
//! [`super::fruit_support::RecoverParams`]): before the refit, each fruit's support gains the
//! scan points of fruit chroma within 10 mm of its sphere and 75° of its sensor-facing pole
//! that no other fruit's surface is nearer — the apple's own points the classifier did not
//! call apple, the largest cause of the model path's excess over the ground-truth points
//! (`fruit_support`'s module documentation). Chosen on seeds 1000 / 2000 (8 scenes each,
//! `--no-recover` → on): mean position front-lit 2.93 → 2.85 / 2.84 → 2.58 mm, back-lit 2.81 →
//! 2.63 / 3.10 → 2.77 mm, occluded < 50 % 2.27 → 2.21 / 2.08 → 1.99 mm, > 50 % 3.79 → 3.60 /
//! 4.28 → 3.69 mm; radius 1.07 → 0.99 / 0.94 → 0.92, 1.18 → 1.12 / 1.11 → 1.05, 0.82 → 0.81 /
//! 0.79 → 0.76, 1.54 → 1.36 / 1.39 → 1.32 mm; the same apples found (396 / 378), false
//! positives 14 → 15 / 11 → 11. Held out once, seeds 10000 / 11000 (8 scenes each, the same
//! binary, `--no-recover` → on): position front-lit 3.00 → 2.79 / 3.38 → 3.20 mm, back-lit
//! 2.82 → 2.68 / 3.07 → 2.92 mm, occluded < 50 % 2.29 → 2.30 / 2.71 → 2.55 mm, > 50 % 3.98 →
//! 3.48 / 3.94 → 3.77 mm; radius 1.06 → 1.05 / 1.14 → 1.16, 1.09 → 1.02 / 1.22 → 1.21, 0.87 →
//! 0.86 / 1.01 → 1.02, 1.42 → 1.33 / 1.41 → 1.41 mm; the same apples found (356 / 353) and
//! false positives (14 / 8). On the 709 held-out apples both paths found (`--pair-errors`) the
//! model path's mean position went 3.07 → 2.90 mm against 2.44 mm for the ground-truth points
//! with the scan prior. The support stage took 10–12 % longer in those runs (median per
//! scene, 273 → 307 / 285 → 314 ms under a load of about 15 on 2 cores) and, nearly idle
//! (load 0.5–1.1, scenes 0–3 of seed 1000, twice each, alternately), 14.8–24.1 ms per scene
//! without and 17.8–30.0 ms with it (means 18.1 and 21.9 ms); the first pass and the
//! scan-prior pass (`fit_scan_fruits`, what issue 7 item 6 times) do not change.
//!
//! Session 16 replaced the recall pass's acceptance rules by a **learned verifier**
//! ([`super::fruit_verifier`], [`RecallParams::verifier`], on by default; `--no-verifier` in
//! `pomona fruits` and the fruits experiment): a random forest on 35 observables of each
//! candidate accepts it by its score, and a second one drops the first-pass fruits it scores
//! as no apple; trained on synthetic scenes from seed 20000 (`fruits --train-verifier
//! models/verifier.json`), embedded in the library. Held out once on seeds 12000 / 13000 (8
//! scenes each, `--no-verifier` → on): apples found 372 → 378 of 390 and 464 → 476 of 485,
//! false positives 16 → 16 and 13 → 11 (`super::fruit_points`, step 12, has every figure).
//!
//! Session 17 added the small-apple step's **fragment groups** ([`super::fruit_fragments`],
//! `SmallParams::fragments`, on by default; `--fragments off` in the fruits experiment) and
//! retrained the verifier with their candidates: the 12.5 mm fragments of an apple seen
//! through leaves that no sphere came from, joined at 25 mm and fitted as one cluster. Held
//! out once on seeds 14000 / 15000 (8 scenes each, off with the session-16 verifier → on):
//! apples found 470 → 473 of 487 and 453 → 463 of 476, false positives 31 → 31 and 13 → 14
//! (`super::fruit_points`, step 13, has every figure).
//!
//! An optional last stage, the **shape fit** ([`FruitOptions::shape_fit`],
//! [`crate::fruit::shape_fit`]), refits every fruit on its inliers with the synthetic
//! generator's apple surface (stalk cavity, calyx, flattening, taper, ribs; all 13 parameters
//! free with Gaussian priors at the generator's mean shape), its axis searched from up and six
//! axes 29° about it, with the size prior of the fits before it, and reports the
//! posterior-weighted mean of the starts' modes. Chosen on seeds 1000 and 2000 (`--scenes 4`,
//! without and with `--shape-fit`; apples at 0.8–2 m, front-lit / back-lit / occluded
//! < 50 % / > 50 %): position 2.79 / 3.14 / 2.06 / 4.08 → 2.47 / 2.33 / 1.42 / 3.77 mm and 2.70 / 3.27
//! / 2.07 / 4.34 → 2.47 / 2.88 / 1.80 / 3.97 mm; radius 1.08 / 1.42 / 0.82 / 1.72 → 0.97 /
//! 0.96 / 0.68 / 1.37 and 0.86 / 1.18 / 0.81 / 1.37 → 0.91 / 1.15 / 0.79 / 1.39 mm; found
//! 155 → 155 of 159 and 192 → 191 of 196, false positives 7 → 7 and 6 → 7. Held out once on
//! seeds 10000 / 11000 (`--scenes 8`, the same binary, without → with `--shape-fit`): found
//! 356 → 356 of 377 and 353 → 353 of 374, false positives 14 → 14 and 8 → 7; position 3.00 /
//! 2.82 / 2.29 / 3.98 → 2.53 / 2.40 / 1.81 / 3.60 mm and 3.38 / 3.07 / 2.71 / 3.94 → 3.17 /
//! 2.50 / 2.12 / 3.84 mm; radius 1.06 / 1.09 / 0.87 / 1.42 → 1.02 / 1.05 / 0.86 / 1.34 and
//! 1.14 / 1.22 / 1.01 / 1.41 → 1.13 / 1.07 / 0.90 / 1.38 mm: better in every condition. It is
//! **off by default** for its cost: 0.9–1.9 million ray evaluations per scene (about 25 000
//! per fruit), 2.4–5.5 s per scene on 2 busy cores, against issue 7 item 6's 50 ms for every
//! apple of a scan (`crate::fruit::shape_fit` says where the time goes). Its shape prior is
//! the benchmark generator's own, so the gain is optimistic for real fruit. Session 16's
//! faster residual (`ShapeFitParams::fast`, the same estimator at about a seventh of the CPU)
//! and its cheaper settings are measured in `crate::fruit::shape_fit`; none kept the gain at
//! the cost a default stage may have, so it stays off.
//!
//! Last on the model path (when the shape fit did not run), the **calibration**
//! ([`FruitOptions::calibration`], [`super::fruit_calibration`], session 16) corrects every
//! fruit's centre and radius by the systematic part of its error, predicted from what the fit
//! knows about itself (visible fraction, range, radius, inliers, angle view–up, recall pass,
//! blocked flag, and the patch axis from its inliers' centroid to its centre), linear in 11
//! features in the frame view / up / side. Diagnosed with the fruits experiment's
//! `--bias-records` / `--bias-report` (experiments/results/fruit_bias.md; seeds 1000 and 2000,
//! 8 scenes each, 774 apples): the default path's centres were +0.96 ± 0.08 mm too far along
//! the view and +0.54 ± 0.07 mm too high, +1.17 ± 0.08 mm along the patch axis; the best
//! constant removed would lower mean position front-lit / back-lit / occluded < 50 % / > 50 %
//! 2.740 / 2.716 / 2.101 / 3.644 → 2.588 / 2.624 / 1.940 / 3.573 mm (fitted on calibration
//! seeds 20000 / 21000, 8 scenes each), this model 2.523 / 2.530 / 1.910 / 3.425 mm. The shipped coefficients
//! (models/fruit_calibration.json, embedded) were fitted on calibration seeds 20000–20023 only
//! (`fruits --scenes 24 --seed 20000 … --fit-calibration models/fruit_calibration.json`, 1124
//! apples). Tuning seeds 1000 / 2000 (`--scenes 8`, the same binary, `--no-calibration` → on):
//! position 2.85 / 2.63 / 2.21 / 3.60 → 2.63 / 2.39 / 1.95 / 3.41 mm and 2.58 / 2.77 / 1.99 /
//! 3.69 → 2.35 / 2.60 / 1.86 / 3.39 mm; radius 0.99 / 1.12 / 0.81 / 1.36 → 0.98 / 1.04 / 0.79
//! / 1.32 and 0.92 / 1.05 / 0.76 / 1.32 → 0.92 / 0.99 / 0.76 / 1.24 mm; the same apples found
//! and false positives. Held out once on seeds 12000 / 13000 (`--scenes 8`, the same binary,
//! `--no-calibration` → on): position 2.67 / 3.26 / 2.45 / 4.04 → 2.43 / 3.05 / 2.24 / 3.79 mm
//! and 3.18 / 2.64 / 2.39 / 3.88 → 2.70 / 2.42 / 2.01 / 3.53 mm; radius 1.10 / 1.26 / 1.06 /
//! 1.44 → 1.01 / 1.26 / 1.00 / 1.44 and 1.19 / 1.07 / 0.94 / 1.46 → 1.07 / 1.06 / 0.88 /
//! 1.39 mm; found 372 → 373 of 390 (one more back-lit apple more than 50 % occluded within
//! r/2) and 464 → 464 of 485, false positives 16 → 15 and 13 → 13: better or equal in every
//! column, so it is on by default. It takes 0.04–0.14 ms per scene (every fruit of it, in
//! those runs). After it the mean offset is 0.1–0.7 % of the mean squared error (from 5.9–16.5 %). It is skipped after the
//! shape fit, whose errors carry no offset to remove (every correction within 0.02 mm or
//! worse). **Calibrated on the synthetic generator**, like the classifier and the shape fit's
//! prior: it learns how the sphere and spheroid fits err on the generator's apple shape under
//! its Kinect model; real fruit needs its own calibration (`pomona fruits --no-calibration`
//! until one is fitted).
//!
//! **The apples more than 50 % occluded (session 17).** Their error is a broad spread, not a
//! tail: on the tuning seeds 1000 and 2000 (`--scenes 8 … --pair-errors`, the 321 such apples
//! found at 0.8–2 m) the default path's mean position error was 3.43 mm, median 2.94, 10 / 25 /
//! 75 / 90 / 95 / 99 % quantiles 1.16 / 2.02 / 4.21 / 6.31 / 7.85 / 11.47 mm, four fits above
//! 10 mm (at most 20.7); the worst 10 % carry 26 % of the summed error and the others average
//! 2.84 mm, as the ground-truth points with the scan prior do on them (2.90 mm, before any
//! calibration). The worst 10 % are small views (true visible fraction 0.25, 80 inliers; 9 of
//! 32 from the recall pass), their radius error twice the others' (mean |e_r| 2.19 against
//! 1.19 mm); their own points alone (an oracle) would give 7.1 instead of 9.2 mm before the
//! calibration, so foreign inliers are part of it, and the ground-truth points 6.4 mm. The
//! calibration's 5 mm cap never bit (largest offset on them 3.05 mm, median 1.4 mm). Trial
//! refits of every fruit from its sphere (before the calibration; mean position more than 50 %
//! occluded): from 3.650 mm on all its inliers, the scan prior's sd 2.0 / 2.5 / 5 % instead of
//! 3.5 % gave 3.645 / 3.646 / 3.763 mm, a sphere instead of the spheroid 4.513 mm, the inliers
//! facing away from the sensor removed 3.548 mm, every foreign inlier removed (an oracle)
//! 3.414 mm; with that rule in the path, from 3.545 mm, the spheroid's flattening prior 0.956 ±
//! 0.03 / 0.90 ± 0.05 / 0.956 ± 0.08 instead of 0.956 ± 0.05 gave 3.662 / 3.544 / 3.542 mm, its
//! axis prior 0.5 / 1.0 rad instead of 0.7 3.569 / 3.562 mm, and the mean of 6–10 refits on
//! random 50–80 % subsets of the inliers 3.525–3.648 mm.
//! Refitted calibrations (the observables with their interactions with the blocked flag, or
//! squared, fitted on seeds 50000–50023, `--no-calibration --bias-records`) gave 3.45 mm more
//! than 50 % occluded on the tuning seeds against 3.43 mm for the shipped one: the linear
//! correction has nothing left to take. So the support refit now drops the **back-facing
//! inliers** ([`SupportParams::min_facing`](super::fruit_support::SupportParams::min_facing);
//! `--no-facing` in `pomona fruits` and the fruits experiment). Tuning seeds 1000 / 2000
//! (`--scenes 8`, before → after): position front-lit / back-lit / occluded < 50 % / > 50 %
//! 2.63 / 2.39 / 1.95 / 3.41 → 2.55 / 2.27 / 1.88 / 3.28 mm and 2.37 / 2.66 / 1.86 / 3.45 → 2.30
//! / 2.65 / 1.84 / 3.38 mm; radius 0.98 / 1.04 / 0.79 / 1.32 → 0.96 / 0.97 / 0.76 / 1.26 and
//! 0.92 / 1.01 / 0.76 / 1.26 → 0.90 / 1.02 / 0.75 / 1.26 mm; the same apples found (396 / 384)
//! and false positives (16 / 8); with `--no-calibration` too, position 2.85 / 2.63 / 2.21 / 3.60
//! → 2.76 / 2.48 / 2.12 / 3.45 mm and 2.60 / 2.84 / 1.99 / 3.75 → 2.54 / 2.83 / 1.98 / 3.69 mm.
//! The calibration refitted on seeds 20000–20023 with the rule changed the tuning seeds' mean
//! position by at most 0.006 mm (more than 50 % occluded 3.333 → 3.338 mm pooled), so the
//! shipped one is kept. Held out once on seeds 14000 / 15000 (`--scenes 8`, the same binary,
//! `--no-facing` → on): position 2.60 / 2.81 / 1.88 / 3.86 → 2.57 / 2.72 / 1.83 / 3.80 mm and
//! 2.56 / 2.94 / 2.37 / 3.46 → 2.49 / 2.87 / 2.25 / 3.46 mm; radius 1.01 / 1.10 / 0.77 / 1.46 →
//! 1.01 / 1.07 / 0.77 / 1.43 and 1.11 / 1.14 / 0.96 / 1.40 → 1.03 / 1.11 / 0.89 / 1.38 mm; the
//! same apples found (470 of 487, 453 of 476) and false positives (31, 13): better or equal in
//! every column, so it is on by default. It costs a few operations per inlier and the refits
//! of the fruits that lost only back-facing points: on seed 1000 (`--scenes 8 --diagnose`, run
//! twice alternately, load 8–11 on 2 cores) 430 against 426 support refits over the 8 scenes,
//! the support stage 24.3 / 34.4 ms per scene on average with the rule against 41.3 / 33.8 ms
//! without it (within the load's noise), and `--no-facing` gives the tables before it exactly.
//!
//! Spheres are fitted to the **full-resolution input points** (in metres), not to the 5 mm voxel
//! centroids the classifier saw: at 0.8 m the sensor samples an apple every 2 mm, and the voxel
//! grid would throw most of that away and average the noise across the surface.
//!
//! The blocked flag (more than 50 % occluded) comes from the model's blocked-apple classifier
//! (§8.6) when the model has one and the fruit's points lie in classified apple segments (the
//! inlier-weighted vote of those segments), and otherwise from the estimated visible fraction
//! (`< 0.5`). [`FruitSummary::blocked_by`] says which.

use serde::Serialize;
use std::time::Instant;

use super::Units;
use super::fruit_calibration::{Calibration, Observables, default_calibration};
use super::fruit_points::chroma_medians;
use super::fruit_points::{RecallParams, RecallResult, recall_fruits};
use super::fruit_size::{FruitContext, SizeParams, SizeReport, refit_oversized, typical_radius};
use super::fruit_support::{SupportParams, SupportReport, refit_support};
use super::model::Model;
use super::predict::{PredictOptions, ScenePrediction, StageTiming, predict_scene};
use crate::class::Class;
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::fruit::whole_fruit::{WholeFruitParams, whole_fruit_radius};
use crate::fruit::{
    LocateParams, LocatedFruit, RayNoiseParams, ShapeFitParams, ShapeFitReport, SightIndex,
    SizePrior, cluster_points, color_fruit_points, find_candidates, refine_candidates_from,
    refit_located,
};
use crate::search::NeighborIndex;
use crate::segment::ColorThresholdParams;

/// The most points each fit of the first pass uses when the scan-prior pass refines it again
/// on all the points ([`fit_scan_fruits`]).
const PILOT_POINTS: usize = 250;

/// Which points are taken as fruit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FruitMethod {
    /// The model's apple segments (the full pipeline), then the recall pass when
    /// [`FruitOptions::recall`] is set.
    #[default]
    Model,
    /// R − G above an Otsu threshold (Mai et al. 2015; no model needed).
    ColorThreshold,
}

impl FruitMethod {
    /// `model` or `color-threshold`.
    pub fn name(self) -> &'static str {
        match self {
            FruitMethod::Model => "model",
            FruitMethod::ColorThreshold => "color-threshold",
        }
    }
}

/// Options of [`find_fruits`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FruitOptions {
    /// Fruit points from the model or the colour threshold.
    pub method: FruitMethod,
    /// Input units; `None`: the model's setting (auto-detect) or auto-detect.
    pub units: Option<Units>,
    /// Clustering, sphere fitting, visibility and the blocked rule.
    pub locate: LocateParams,
    /// The colour threshold of [`FruitMethod::ColorThreshold`].
    pub color: ColorThresholdParams,
    /// The model path's second pass for the apples the classifier missed
    /// ([`super::fruit_points`]); `None` keeps the classifier's apple points alone. Default
    /// `Some(default)`.
    pub recall: Option<RecallParams>,
    /// The size-consistency step ([`super::fruit_size`]): fruits much larger than the scan's
    /// typical fruit are refitted with the radius bounded; `None` leaves it out. Default
    /// `Some(default)`. The typical radius also sets the radius bounds of the recall pass's
    /// small-apple step ([`super::fruit_points::SmallParams`]).
    pub size: Option<SizeParams>,
    /// The scan's own size prior: when the scan has a typical radius ([`typical_radius`]) and
    /// `locate.size_prior` is `None`, the first pass is fitted again with a Gaussian prior on
    /// the radius of mean the typical radius and this relative standard deviation of the
    /// diameter (the fruits of one tree are of similar size). It needs no cultivar, unlike
    /// [`crate::fruit::SizePrior::fuji`]. `None` leaves it out. Default `Some(0.035)` (module
    /// documentation).
    pub scan_prior: Option<f64>,
    /// The support refit ([`super::fruit_support`]), last, on the model path: every fruit
    /// refitted on its inliers without those another fruit explains better, the
    /// leaf-coloured ones and those facing away from the sensor, and with the fruit-coloured scan points its sphere's sensor-facing
    /// cap explains best ([`SupportParams::recover`]). `None` leaves it out. Default
    /// `Some(default)`.
    pub support: Option<SupportParams>,
    /// The shape fit ([`crate::fruit::shape_fit`]), last, on every fruit: the generator's apple
    /// surface fitted to its inliers, its axis searched from several starts about the
    /// spheroid's "up", with the size prior of the fits before it (the scan prior or the
    /// cultivar's). `None` leaves it out. Default `None` (module documentation).
    pub shape_fit: Option<ShapeFitParams>,
    /// The calibration ([`super::fruit_calibration`]), last, on the model path when the shape
    /// fit did not run: every fruit's centre and radius corrected by the systematic part of its
    /// error predicted from what the fit knows about itself. `None` leaves it out. Default the
    /// shipped calibration (models/fruit_calibration.json, fitted on the synthetic generator's
    /// scenes; real fruit needs its own).
    pub calibration: Option<Calibration>,
    /// The whole fruit's best-fit sphere radius ([`crate::fruit::whole_fruit`]), reported
    /// beside every fruit's radius as [`FruitSummary::whole_sphere_radius`]: from the fit
    /// before the calibration, its inliers, the viewpoint and the spheroid's "up". A different
    /// quantity from the reported radius (the caliper radius the orchard's truth and the
    /// calibration use); the YCB check's. `None` (default) leaves it out.
    pub whole_fruit: Option<WholeFruitParams>,
}

impl Default for FruitOptions {
    fn default() -> Self {
        FruitOptions {
            method: FruitMethod::Model,
            units: None,
            locate: LocateParams::default(),
            color: ColorThresholdParams::default(),
            recall: Some(RecallParams::default()),
            size: Some(SizeParams::default()),
            scan_prior: Some(0.035),
            support: Some(SupportParams::default()),
            shape_fit: None,
            // The embedded file is checked by the tests (fruit_calibration).
            calibration: default_calibration().ok(),
            whole_fruit: None,
        }
    }
}

/// Where a fruit's blocked flag came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum BlockedSource {
    /// The model's blocked-apple classifier.
    Classifier,
    /// The estimated visible fraction (< 0.5 means blocked).
    VisibleFraction,
}

/// Which stage of [`find_fruits`] produced a fruit (for diagnostics: the stages differ in the
/// points their fits see).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FruitOrigin {
    /// The first pass, refitted with the scan's own size prior when `prior` is set.
    FirstPass {
        /// The scan-prior pass refitted it ([`FruitOptions::scan_prior`]).
        prior: bool,
    },
    /// The size-consistency step's refit of an oversized first-pass fruit.
    SizeStep,
    /// The recall pass ([`super::fruit_points`]).
    Recall,
}

/// One located fruit, as `pomona fruits` reports it. Lengths are metres.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FruitSummary {
    /// Running number.
    pub id: usize,
    /// Sphere centre, in the frame of the input (metres).
    pub center: [f64; 3],
    /// Sphere radius.
    pub radius: f64,
    /// 2 × radius.
    pub diameter: f64,
    /// Supporting points.
    pub inliers: usize,
    /// RMS of ‖p − c‖ − r over the inliers.
    pub rms: f64,
    /// Estimated fraction of the silhouette seen.
    pub visible_fraction: f64,
    /// More than 50 % occluded.
    pub blocked: bool,
    /// Which rule set `blocked`.
    pub blocked_by: BlockedSource,
    /// Predicted segments holding its inliers (model method), ascending.
    pub segments: Vec<usize>,
    /// The whole fruit's least-squares sphere radius estimated from the view
    /// ([`FruitOptions::whole_fruit`]; absent when that is off). Not the caliper radius.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub whole_sphere_radius: Option<f64>,
}

/// Everything [`find_fruits`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct FruitScene {
    /// How the fruit points were chosen.
    pub method: FruitMethod,
    /// Input unit.
    pub units: Units,
    /// Input points.
    pub points: usize,
    /// Points taken as fruit.
    pub fruit_points: usize,
    /// The rows of the input taken as fruit, ascending: the first pass's fruit points (what its
    /// clusters were built from) and the inliers of the fruits the recall pass added.
    pub fruit_rows: Vec<usize>,
    /// Clusters of fruit points.
    pub clusters: usize,
    /// The R − G threshold used (colour method).
    pub threshold: Option<f64>,
    /// The fruits.
    pub fruits: Vec<FruitSummary>,
    /// The located fruits with their inlier indices (into the input points).
    pub located: Vec<LocatedFruit>,
    /// Per located fruit, the stage that produced it.
    pub origins: Vec<FruitOrigin>,
    /// The classifier's prediction (model method).
    pub prediction: Option<ScenePrediction>,
    /// The recall pass (model method with [`FruitOptions::recall`]): its threshold and every
    /// candidate sphere with its evidence.
    pub recall: Option<RecallResult>,
    /// The scan's typical fruit radius ([`typical_radius`] of the first pass), when it has
    /// enough well-seen fruits.
    pub typical_radius: Option<f64>,
    /// What the size-consistency step did (when it ran).
    pub size: Option<SizeReport>,
    /// What the support refit did (when it ran: model method with [`FruitOptions::support`]).
    pub support: Option<SupportReport>,
    /// What the shape fit did (when it ran: [`FruitOptions::shape_fit`]).
    pub shape_fit: Option<ShapeFitReport>,
    /// Fruits the calibration corrected ([`FruitOptions::calibration`]; 0 when it did not run).
    pub calibrated: usize,
    /// Stage timings.
    pub timings: Vec<StageTiming>,
    /// Warnings from the prediction.
    pub warnings: Vec<String>,
}

/// Locates every fruit of a scan. `model` is required for [`FruitMethod::Model`] and is also
/// used, when given, for its units setting with the colour method. Fruits are reported in the
/// input's frame in metres whatever the input unit.
pub fn find_fruits(
    cloud: &PointCloud,
    model: Option<&Model>,
    opts: &FruitOptions,
) -> Result<FruitScene> {
    if cloud.is_empty() {
        return Err(Error::InvalidInput("the scan has no points".into()));
    }
    let mut timings = Vec::new();
    let mut warnings = Vec::new();
    let units = opts
        .units
        .or(model.map(|m| m.pipeline.units))
        .unwrap_or(Units::Auto)
        .resolve(cloud);
    let metric = units.to_metres(cloud);
    let viewpoint = metric.viewpoint.unwrap_or([0.0; 3]);
    let t = Instant::now();
    let (fruit_rows, threshold, prediction) = match opts.method {
        FruitMethod::ColorThreshold => {
            let (rows, thr) = color_fruit_points(&metric, &opts.color)?;
            (rows, Some(thr), None)
        }
        FruitMethod::Model => {
            let model = model
                .ok_or_else(|| Error::InvalidParameter("the model method needs a model".into()))?;
            let pred = predict_scene(cloud, model, &PredictOptions { units: Some(units) })?;
            timings.extend(pred.timings.iter().cloned());
            warnings.extend(pred.warnings.iter().cloned());
            let rows: Vec<usize> = (0..pred.labels.len())
                .filter(|&i| pred.labels[i] == Class::Apple.id())
                .collect();
            (rows, None, Some(pred))
        }
    };
    timings.push(StageTiming {
        stage: "fruit points".into(),
        seconds: t.elapsed().as_secs_f64(),
    });
    let t = Instant::now();
    let clusters = cluster_points(&metric.positions, &fruit_rows, &opts.locate.clusters)?;
    // One line-of-sight index of the scan serves the first pass and the recall pass.
    let sight = opts
        .locate
        .see_through
        .as_ref()
        .map(|st| SightIndex::new(&metric.positions, viewpoint, st.cell));
    let fit = fit_scan_fruits(
        &metric.positions,
        &clusters,
        viewpoint,
        opts,
        sight.as_ref(),
    )?;
    timings.push(StageTiming {
        stage: "spheres".into(),
        seconds: t.elapsed().as_secs_f64() - fit.prior_seconds,
    });
    if fit.prior.is_some() {
        timings.push(StageTiming {
            stage: "scan size prior".into(),
            seconds: fit.prior_seconds,
        });
    }
    let ScanFit {
        mut located,
        typical_radius: typical,
        prior: scan_locate,
        ..
    } = fit;
    let mut fruit_rows = fruit_rows;
    let locate_params = scan_locate.as_ref().unwrap_or(&opts.locate);
    let recall_on =
        matches!((&prediction, &opts.recall), (Some(_), Some(_))) && metric.colors.is_some();
    let recover_on = prediction.is_some()
        && metric.colors.is_some()
        && opts.support.is_some_and(|sp| sp.recover.is_some());
    let index = if recall_on || typical.is_some() || recover_on {
        Some(NeighborIndex::from_cloud(&metric)?)
    } else {
        None
    };
    let first_origin = FruitOrigin::FirstPass {
        prior: scan_locate.is_some(),
    };
    let mut origins = vec![first_origin; located.len()];
    let mut size = None;
    if let (Some(sp), Some(t), Some(index)) = (&opts.size, typical, &index) {
        let tm = Instant::now();
        size = Some(size_step(
            &metric.positions,
            viewpoint,
            index,
            sight.as_ref(),
            &mut located,
            &fruit_rows,
            t,
            locate_params,
            sp,
        )?);
        timings.push(StageTiming {
            stage: "size".into(),
            seconds: tm.elapsed().as_secs_f64(),
        });
        origins = vec![first_origin; located.len()];
        for &k in size.iter().flat_map(|r: &SizeReport| &r.refits) {
            if let Some(o) = origins.get_mut(k) {
                *o = FruitOrigin::SizeStep;
            }
        }
    }
    let recall = match (&prediction, &opts.recall, &index) {
        (Some(pred), Some(rp), Some(index)) if metric.colors.is_some() => {
            let t = Instant::now();
            let depth = model.and_then(|m| m.pipeline.preprocess.depth.as_ref());
            let r = recall_fruits(
                &metric,
                index,
                pred,
                &located,
                viewpoint,
                locate_params,
                depth,
                sight.as_ref(),
                typical,
                rp,
            )?;
            // The first-pass fruits the shape rules judge branch spheres (fruit_shape).
            for &k in r.dropped_first.iter().rev() {
                if k < located.len() {
                    located.remove(k);
                    origins.remove(k);
                }
            }
            for f in r.accepted() {
                fruit_rows.extend_from_slice(&f.inliers);
                located.push(f.clone());
                origins.push(FruitOrigin::Recall);
            }
            fruit_rows.sort_unstable();
            fruit_rows.dedup();
            timings.push(StageTiming {
                stage: "recall".into(),
                seconds: t.elapsed().as_secs_f64(),
            });
            Some(r)
        }
        _ => None,
    };
    let support = match (&prediction, &opts.support) {
        (Some(pred), Some(sp)) => {
            let t = Instant::now();
            // The recall pass computed the same medians of the same points when it ran.
            let medians = match &recall {
                Some(r) => r.chroma_medians,
                None => metric
                    .colors
                    .as_deref()
                    .map_or((None, None), |c| chroma_medians(c, &pred.labels)),
            };
            let r = refit_support(
                &metric.positions,
                metric.colors.as_deref(),
                medians,
                viewpoint,
                index.as_ref(),
                &mut located,
                locate_params,
                sp,
            )?;
            timings.push(StageTiming {
                stage: "support".into(),
                seconds: t.elapsed().as_secs_f64(),
            });
            Some(r)
        }
        _ => None,
    };
    let shape_fit = match &opts.shape_fit {
        Some(sp) => {
            let t = Instant::now();
            let up = locate_params.spheroid.map_or([0.0, -1.0, 0.0], |s| s.up);
            let prior = locate_params.size_prior.map(|p| p.radius());
            let r = refit_located(&metric.positions, viewpoint, &mut located, up, prior, sp)?;
            timings.push(StageTiming {
                stage: "shape fit".into(),
                seconds: t.elapsed().as_secs_f64(),
            });
            Some(r)
        }
        None => None,
    };
    let mut fruits: Vec<FruitSummary> = located
        .iter()
        .enumerate()
        .map(|(id, f)| summarise(id, f, prediction.as_ref()))
        .collect();
    if let Some(wp) = &opts.whole_fruit {
        let up = locate_params.spheroid.map_or([0.0, -1.0, 0.0], |s| s.up);
        for (f, s) in located.iter().zip(fruits.iter_mut()) {
            let w =
                whole_fruit_radius(&metric.positions, &f.inliers, &f.sphere, viewpoint, up, wp)?;
            s.whole_sphere_radius = Some(w.radius);
        }
    }
    let calibrated = match (&opts.calibration, &prediction, &opts.shape_fit) {
        (Some(cal), Some(_), None) => {
            let t = Instant::now();
            let up = locate_params.spheroid.map_or([0.0, -1.0, 0.0], |s| s.up);
            let n = calibrate(
                cal,
                &metric.positions,
                viewpoint,
                up,
                &mut located,
                &origins,
                &mut fruits,
            );
            timings.push(StageTiming {
                stage: "calibration".into(),
                seconds: t.elapsed().as_secs_f64(),
            });
            n
        }
        _ => 0,
    };
    Ok(FruitScene {
        method: opts.method,
        units,
        points: cloud.len(),
        fruit_points: fruit_rows.len(),
        fruit_rows,
        clusters: clusters.len(),
        threshold,
        fruits,
        located,
        origins,
        prediction,
        recall,
        typical_radius: typical,
        size,
        support,
        shape_fit,
        calibrated,
        timings,
        warnings,
    })
}

/// The calibration stage: every fruit whose frame is defined corrected by `cal`
/// ([`Calibration::apply`]), its summary's centre, radius and diameter with it. Returns how
/// many were corrected.
fn calibrate(
    cal: &Calibration,
    positions: &[[f64; 3]],
    viewpoint: [f64; 3],
    up: [f64; 3],
    located: &mut [LocatedFruit],
    origins: &[FruitOrigin],
    fruits: &mut [FruitSummary],
) -> usize {
    let mut n = 0;
    for ((f, s), o) in located.iter_mut().zip(fruits.iter_mut()).zip(origins) {
        if let Some((obs, frame)) = Observables::of(f, *o, s.blocked, positions, viewpoint, up) {
            cal.apply(f, &obs, &frame);
            s.center = f.sphere.center;
            s.radius = f.sphere.radius;
            s.diameter = 2.0 * f.sphere.radius;
            n += 1;
        }
    }
    n
}

/// The fruits of one scan as [`find_fruits`] fits them from its fruit-point clusters, before
/// the size step and the recall pass: "every apple fitted" (issue 7 item 6). Returned by
/// [`fit_scan_fruits`].
#[derive(Debug, Clone, PartialEq)]
pub struct ScanFit {
    /// The located fruits: refitted with the scan's own size prior when it ran
    /// (`prior` is `Some`), else the first pass's.
    pub located: Vec<LocatedFruit>,
    /// The scan's typical fruit radius ([`typical_radius`] of the first pass), when
    /// [`FruitOptions::size`] is set and the scan has enough well-seen fruits.
    pub typical_radius: Option<f64>,
    /// The locate settings with the scan's size prior, when the scan-prior pass ran (later
    /// stages fit with these).
    pub prior: Option<LocateParams>,
    /// Wall time of the scan-prior pass (0 when it did not run), seconds.
    pub prior_seconds: f64,
}

/// Fits every fruit of `clusters` (lists of indices into `positions`, metres, seen from
/// `viewpoint`) with `opts.locate` ([`find_candidates`], then
/// [`crate::fruit::refine_candidates`]: a pilot on at most 250 points per fit, `PILOT_POINTS`,
/// when the scan-prior pass may follow, see the module documentation); then,
/// when `opts.scan_prior` is set, `opts.locate.size_prior` is `None` and the first pass gives a
/// typical radius (`opts.size`), refines the *same* candidates again with the scan's own size
/// prior (mean the typical radius, relative sd `opts.scan_prior`). The search (RANSAC, the
/// line-of-sight test, the adaptive refit) does not depend on the size prior, so this is the
/// result a second full [`crate::fruit::locate_fruits`] pass with the prior gives (up to the
/// fits' stopping tolerances, as they start from the first pass's), at the cost of the
/// refinement alone. `sight` is the scan's line-of-sight index when the caller has one
/// (see [`crate::fruit::locate_fruits_with_sight`]).
pub fn fit_scan_fruits(
    positions: &[[f64; 3]],
    clusters: &[Vec<usize>],
    viewpoint: [f64; 3],
    opts: &FruitOptions,
    sight: Option<&SightIndex>,
) -> Result<ScanFit> {
    let candidates = find_candidates(positions, clusters, viewpoint, &opts.locate, sight)?;
    // When the scan-prior pass may follow, the first pass is a pilot: its fits use at most
    // PILOT_POINTS points each (every point still counted as inlier or not), and the pass
    // after it, on all the points, starts from them.
    let pilot = (opts.scan_prior.is_some() && opts.locate.size_prior.is_none())
        .then_some(opts.locate.ray_fit)
        .flatten()
        .map(|rp| LocateParams {
            ray_fit: Some(RayNoiseParams {
                max_points: Some(PILOT_POINTS),
                ..rp
            }),
            ..opts.locate
        });
    let first = refine_candidates_from(
        positions,
        &candidates,
        viewpoint,
        pilot.as_ref().unwrap_or(&opts.locate),
        None,
    )?;
    let mut located: Vec<LocatedFruit> = first.iter().map(|r| r.fruit.clone()).collect();
    let typical = opts.size.and_then(|sp| typical_radius(&located, &sp));
    let mut prior = None;
    let mut prior_seconds = 0.0;
    if pilot.is_some() && typical.is_none() {
        // No scan-prior pass after the pilot: the first pass again on all the points.
        located = refine_candidates_from(
            positions,
            &candidates,
            viewpoint,
            &opts.locate,
            Some(&first),
        )?
        .into_iter()
        .map(|r| r.fruit)
        .collect();
    }
    if let (Some(rel), Some(t)) = (opts.scan_prior, typical)
        && opts.locate.size_prior.is_none()
    {
        let locate = LocateParams {
            size_prior: Some(SizePrior::new(2.0 * t, rel * 2.0 * t)),
            ..opts.locate
        };
        let tp = Instant::now();
        located = refine_candidates_from(positions, &candidates, viewpoint, &locate, Some(&first))?
            .into_iter()
            .map(|r| r.fruit)
            .collect();
        prior_seconds = tp.elapsed().as_secs_f64();
        prior = Some(locate);
    }
    Ok(ScanFit {
        located,
        typical_radius: typical,
        prior,
        prior_seconds,
    })
}

/// The size-consistency step ([`refit_oversized`]) with `rows` (the first pass's fruit points)
/// as the points a refit may use.
#[allow(clippy::too_many_arguments)]
fn size_step(
    positions: &[[f64; 3]],
    viewpoint: [f64; 3],
    index: &NeighborIndex,
    sight: Option<&SightIndex>,
    located: &mut Vec<LocatedFruit>,
    rows: &[usize],
    typical: f64,
    locate: &LocateParams,
    params: &SizeParams,
) -> Result<SizeReport> {
    let mut mask = vec![false; positions.len()];
    for &i in rows {
        if let Some(m) = mask.get_mut(i) {
            *m = true;
        }
    }
    let ctx = FruitContext {
        positions,
        viewpoint,
        index,
        sight,
        fruit_mask: &mask,
    };
    refit_oversized(&ctx, located, typical, locate, params)
}

fn summarise(id: usize, f: &LocatedFruit, pred: Option<&ScenePrediction>) -> FruitSummary {
    let mut segments: Vec<usize> = Vec::new();
    let (mut votes_blocked, mut votes_open) = (0usize, 0usize);
    if let Some(p) = pred {
        for &i in &f.inliers {
            let s = p.point_segments[i];
            if s < 0 {
                continue;
            }
            let s = s as usize;
            segments.push(s);
            match p.segments[s].blocked {
                Some(true) => votes_blocked += 1,
                Some(false) => votes_open += 1,
                None => {}
            }
        }
    }
    segments.sort_unstable();
    segments.dedup();
    let (blocked, blocked_by) = if votes_blocked + votes_open > 0 {
        (votes_blocked > votes_open, BlockedSource::Classifier)
    } else {
        (f.blocked, BlockedSource::VisibleFraction)
    };
    FruitSummary {
        id,
        center: f.sphere.center,
        radius: f.sphere.radius,
        diameter: 2.0 * f.sphere.radius,
        inliers: f.inliers.len(),
        rms: f.rms,
        visible_fraction: f.visible_fraction,
        blocked,
        blocked_by,
        segments,
        whole_sphere_radius: None,
    }
}
