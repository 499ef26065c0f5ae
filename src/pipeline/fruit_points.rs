//! Fruit-point recall for the model path of `pomona fruits` (issue 7 item 5): a second pass that
//! finds the apples the classifier missed.
//!
//! The classifier labels region-growing segments, and on an orchard scan many small or heavily
//! occluded apples end up in segments it calls leaf or branch (their few points are an apple
//! fragment classified as leaf, or were grown into a leaf segment): on the first 4 scenes of the
//! fruits experiment, 36 of the 44 missed apples had under 10 % of their points labelled apple.
//! Their colour still says apple. The pass therefore:
//!
//! 1. **Learns the scan's own colours** from the classifier: the R − G threshold is the midpoint
//!    between the median R − G of the points labelled apple and of those labelled leaf
//!    ([`RecallParams::colour_split`]); without both classes it falls back to Otsu (§3.3).
//!    Backlight darkens the apples and the leaves alike, so the threshold follows the lighting.
//! 2. Takes as **candidate points** the points above that threshold that no fruit of the first
//!    pass already explains (not its inliers, not inside its sphere grown by the shell), inside
//!    the model's depth window when it has one.
//! 3. Clusters them and fits spheres exactly as the first pass does
//!    ([`crate::fruit::locate_fruits`], with the line-of-sight test against the whole scan).
//! 4. **Confirms** each candidate sphere by the scan around it ([`CandidateEvidence`]): most of
//!    the scan points in the sphere's visible shell must have the fruit colour
//!    ([`RecallParams::min_shell_colour`]) — a sphere fitted to reddish specks among leaves or
//!    to a thin twig has a shell of leaf — and its inliers must be a fair share of their cluster
//!    ([`RecallParams::min_cluster_share`]): spheres carved out of a post, the trunk or a patch
//!    of soil explain little of it. Candidates within `merge_factor`·(r1 + r2) of a first-pass
//!    fruit are dropped as duplicates.
//! 5. **Small, mostly hidden apples** ([`RecallParams::small`], [`SmallParams`]), when the scan
//!    has a typical fruit radius r̃ ([`super::fruit_size::typical_radius`]): an apple seen
//!    through leaves returns 20–50 points, and a 5 mm shell at 1.8 m (depth noise σ ≈ 5 mm)
//!    keeps fewer than the 20 inliers the spheres above need. The candidate points that no
//!    sphere of step 3 explains are clustered again (down to 12 points) and fitted with a
//!    lower inlier minimum (15), a wider shell (8 mm) and the radius held within ±15 % of r̃;
//!    a sphere is kept under stricter evidence (shell colour ≥ 0.8, 0.7 since step 8,
//!    cluster share ≥ 0.6).
//!    These settings were chosen on the first 4 scenes of seeds 0 and 1000 of the fruits
//!    experiment (inlier minimum 12 / 15, shell colour 0.6 / 0.7 / 0.8, τ 6 / 8 / 10 mm,
//!    band 10 / 15 / 25 %).
//!
//!    **Why some pure 20–29-point apple clusters get no sphere** (session 10; fruits
//!    experiment `--scenes 4 --seed 1000 / 3000 --min-points 30 --breakdown-scenes 0 --model
//!    models/default.json --diagnose`, on 28562b9): the three such missed apples' clusters (29,
//!    23 and 20 points) do reach this step's RANSAC, but its spheres on so few points (15–27
//!    inliers, τ 8 mm) lie 0.6–1.5 r from the apple, and the line-of-sight test, which
//!    judges RANSAC's sphere before any refinement (ball 0.5 r, at most 3 points seen through
//!    under 80 inliers), sees 7–41 scan points through them: rejected, correctly for those
//!    spheres. Without the test, the refined sphere (noise-adaptive shell, ray-weighted fit,
//!    spheroid) of two of them lies on the apple. **Tried and left out**: the test on the
//!    refined sphere instead (every RANSAC sphere of the step refined, then tested): on
//!    28562b9 seed 1000 151 → 151 of 160 found, false positives 10 → 9; seed 3000 222 → 223
//!    of 240, 20 → 21; held out, seed 0 (8 scenes) 365 → 366 of 389, 24 → 24, seed 2000 193
//!    of 197, 9 either way; the test on the sphere after the adaptive refit alone changed
//!    nothing. On 5b0c97f (Levenberg–Marquardt refits) it changed nothing on any of the four
//!    (seed 1000 153 / FP 10, 3000 222 / 23, 0 364 / 21, 2000 192 / 11 either way), and
//!    refining the spheres the test would reject cost time (on 28562b9 the fruit stage took
//!    212 → 224–227 ms a scene, one thread, seed 3000 scenes 0–1, load 5.5–7.5).
//! 6. **Shape** ([`RecallParams::shape`], [`super::fruit_shape`]): the curvature of a sphere's
//!    inliers tells an apple (curved both ways) from a branch, the trunk or a post (curved one
//!    way, flat, or far more one way than the other). First-pass fruits of many inliers on
//!    such a surface and without the fruit colour around them are dropped
//!    ([`RecallResult::dropped_first`]: most false positives of the model path were spheres
//!    on branch points the classifier labelled apple; they are reported with their evidence
//!    in [`RecallResult::dropped`]); a candidate's shell-colour minimum is raised when its
//!    surface is not curved both ways and lowered when it is (an apple is only partly of the
//!    fruit colour).
//! 7. **Hidden slivers** (session 12; [`RecallParams::chroma`], [`RecallParams::reoffer_dropped`],
//!    [`SmallParams::fixed_radius`]). Most apples the pass still missed were slivers (10–30 %
//!    visible, 15–60 points) seen through leaves: their candidate spheres lay on the apple but
//!    were rejected, or no sphere was proposed at all. On a sliver the curvature of the shape
//!    rules is undetermined (standard errors 0.3–2), so the shell-colour minimum stays at the
//!    step's (0.6, or 0.8 from 40 inliers / in the small step), while a sliver's shell holds
//!    the leaves around it (0.45–0.8 fruit colour). Three steps:
//!    - **Chromatic redness** ([`ChromaParams`]): R − G falls with the light, bark and posts
//!      pass the R − G threshold as well as apples do; (R − G)/(R + G + B) of a candidate's
//!      inliers, relative to the median of the classifier's apple points, separates them:
//!      on the candidates of seeds 1000 and 2000 (8 scenes each) those within r/2 of an apple
//!      had ratios mostly ≥ 0.7, the others mostly ≤ 0.8 (ratio ≥ 0.9: 98 and 11; < 0.6: 5 and
//!      192). A candidate below 0.6 is rejected; one at 0.8 or above needs only a shell colour
//!      of 0.45 (main step) or 0.6 (small step; 0.45 there kept 3 false candidates for 1 true
//!      one).
//!    - **Dropped spheres' points offered again**: the points of a first-pass fruit the shape
//!      rules drop were still "explained" by it, so an apple under a sphere that straddled it
//!      and a branch (or a true apple dropped) could not be found again.
//!    - **Fixed-radius proposals** ([`super::fruit_fixed`]): a small-step cluster RANSAC gives
//!      no sphere is fitted with the radius fixed at r̃ (the centre alone, from a start r̃
//!      behind the points), then tested, refined and judged as every small-step candidate.
//!
//!    Chosen on seeds 1000 and 2000 (`fruits --scenes 8 --seed S --min-points 30
//!    --breakdown-scenes 0 --model models/default.json --diagnose`, the `CAND` lines now name
//!    the rejecting rule), apples at 0.8–2 m found and false positives, before → after: seed
//!    1000 385 → 395 of 407, 29 → 29; seed 2000 371 → 375 of 395, 24 → 22. Held out: seed 3000 (4 scenes) 226 → 231 of 240 (back-lit 95.7 → 98.3 %,
//!    over 50 % occluded 87.3 → 92.2 %), false positives 12 → 12; seed 0 (8 scenes) 365 → 370 of
//!    385 (back-lit 92.9 → 95.1 %, over 50 % occluded 89.2 → 91.6 %), 31 → 31; mean position
//!    error over 50 % occluded 4.68 → 4.81 and 4.31 → 4.39 mm (harder apples found). The
//!    held-out seeds were looked at three times (the R − G rule below with the radius rule,
//!    an intermediate version, these rules), so they are not strictly held out for the radius
//!    rule's removal. Ablations on the tuning seeds of the intermediate version (small-step
//!    apple-red minimum 0.45, radius rule on): offering dropped points again +3 / +0 apples,
//!    +2 / +1 false positives; the fixed-radius proposals +1 / +2 apples, +2 / +2.
//!    **Tried and left out**: rejecting candidates larger than 1.1 r̃ (chosen on the tuning
//!    seeds: 5 fewer false positives there; held out it rejected 3 true apples of 180–725
//!    inliers at 1.10–1.22 r̃, and with the chroma minimum it changed nothing on the tuning
//!    seeds); lowering the shell-colour minimum by the inliers' R − G reaching the apple
//!    median instead of the chroma (seeds 1000 / 2000: +2 / +2 apples, false positives equal;
//!    the chroma rules with the other two steps: see above).
//!
//! 8. **False positives of the model path** (session 13; [`ChromaParams::first_split`],
//!    [`ChromaParams::flat_se`], [`SmallParams::min_shell_colour`]). On seeds 1000 and 2000
//!    (8 scenes each, the command above; the fruits example's `FRUIT` lines print each
//!    fruit's chroma and the two medians) most false positives were first-pass spheres: 20–67
//!    inliers on leaf points the classifier labelled apple, and 100–190 inliers on dull
//!    branches, 1.1–1.4 r̃. A chroma minimum 0.3 of the way from the classifier's leaf median
//!    to its apple median keeps every true first-pass apple (the lowest at 0.40, 0.39 and
//!    0.36 of the way on seeds 1000, 2000 and 5000) and takes 11 of 28, 7 of 17 and 4 of 17
//!    of their first-pass false positives at 0.8–2 m. On the fresh seed 5000 the session-12
//!    chroma rules had added red-branch spheres: 40–280 inliers, not doubly curved with a
//!    settled curvature (standard error of κ_min 0.07–0.25, against 0.32–0.46 on the true
//!    apples among those candidates), kept because the apple-red minimum (0.45) overrode the
//!    shape rules' 0.8. Three changes:
//!    - **Leaf-coloured first-pass fruits** are dropped ([`ChromaParams::first_split`]: the
//!      inliers' chroma below 0.3 of the way from the leaf median to the apple median, the
//!      medians at least 0.05 apart), like the shape rules' branch spheres (their points are
//!      offered again).
//!    - **Settled flat candidates** keep the shape rules' minimum however red
//!      ([`ChromaParams::flat_se`], [`ShapeParams::settled_flat`]).
//!    - The small-apple step's **shell-colour minimum is 0.7** (was 0.8): with the chroma
//!      minimum rejecting brown candidates, 0.7 found one apple more on seed 2000 and no
//!      false positive more on seeds 1000, 2000 and 5000. It also keeps an apple whose
//!      candidate moves from the main step to the small step when a dropped sphere's points
//!      are offered again (below).
//!
//!    `fruits --scenes 8 --seed S --min-points 30 --breakdown-scenes 0 --model
//!    models/default.json --diagnose`, with `--no-session13-recall` (the three off) and
//!    without (the same binary), apples at 0.8–2 m found and false positives: tuning seed 1000
//!    393 → 393 of 407, 31 → 19; seed 2000 374 → 375 of 395, 22 → 14; seed 5000 (looked at
//!    for its false positives) 414 → 414 of 432, 31 → 22. Held out (seeds 6000 and 7000, run
//!    once): 427 → 427 of 446, false positives 31 → 22, and 426 → 426 of 442, 27 → 20;
//!    recognition per condition unchanged (6000: front-lit 96.7 %, back-lit 94.6 %, occluded
//!    < 50 % 98.0 %, > 50 % 92.9 %; 7000: 96.2 / 96.6 / 98.9 / 92.4 %), mean position error
//!    front-lit 3.33 → 3.30 mm and > 50 % occluded 4.56 → 4.53 mm on 6000, the rest and every
//!    radius error unchanged to 0.01 mm. None of the 20 fruits dropped for their colour there
//!    lay on an apple. A second look at the held-out seeds (not used to choose): without the
//!    0.7 minimum, seed 6000 gives 426 of 446 apples and 20 false positives (7000 as above):
//!    the 0.7 minimum kept 3 more candidates there, 2 on no apple and one on the apple whose
//!    main-step candidate had moved to the small step.
//!
//!    **Measured and left out**, from the `FRUIT` and `CAND` lines of the tuning runs (not
//!    run): dropping the dull large first-pass spheres (radius above 1.1 r̃ and chroma below
//!    0.3 of the apple median: 9 false positives on seed 1000, but on seed 5000 a true apple of
//!    105 inliers at 0.24 and 1.11 r̃, and on seed 2000 one at 0.32); an inlier RMS (or RMS /
//!    z²) ceiling for spheres fitted over two apples or an apple and a leaf (the true apples
//!    seen at 0.5–0.8 m have RMS / z² as high); the apple-red minimum at 0.7 of the apple
//!    median instead of 0.8 (re-judged: +0 / +2 / +1 candidates on apples for +4 / +1 / +5 on
//!    none).
//!
//! 9. **Front-facing proposals** (session 14; [`RecallParams::front_facing`]). On a sliver the
//!    cap is as well fitted by a sphere bulging away from the sensor (its centre in front of
//!    the points, the points on its far half) as by the apple: on seeds 1000 and 2000 (8 scenes
//!    each, the command of step 7) four candidates held 17–35 apple points on the far half of
//!    their sphere (3 of the 34 missed apples; one such sphere was kept and was a false
//!    positive). A candidate with less than half of its inliers on the sensor-facing half of its
//!    sphere is proposed again with the radius fixed at r̃ ([`super::fruit_fixed`], from a
//!    start behind the points) and replaced by that fit when it holds the step's inlier
//!    minimum, passes the line-of-sight test and, refined, faces the sensor. Apples at 0.8–2 m
//!    found and false positives, without → with (the same binary, `--no-front-facing`): seed
//!    1000 393 → 394 of 407, 19 → 20; seed 2000 375 → 377 of 395, 14 → 13 (back-lit 96.7 →
//!    97.6 %, over 50 % occluded 88.4 → 89.5 %). Held out (seeds 8000 and 9000, run once):
//!    428 → 428 of 449, false positives 23 → 23 (one on a leaf gone, one 0.52 r from an
//!    unscored 21-point apple new); 401 → 402 of 424 (back-lit 94.8 → 95.2 %, over 50 %
//!    occluded 87.6 → 88.2 %), 14 → 15 (the new one 0.36 r from an apple another sphere
//!    found); mean position and radius errors within 0.01 mm in every row.
//!
//!    **Where the 34 missed apples of seeds 1000 and 2000 were lost** (before this step;
//!    session 14, `MISS` lines with a trace of every extraction round): 12 had a candidate
//!    within r/2 that the rules above rejected; 5 had fewer than 20 points of the fruit colour;
//!    4 had their points in fragments below the clusters' and the small step's minimums; 3 had
//!    a sphere on the far side of their cap (this step); 3 were covered by one sphere over the
//!    apple and a neighbour or a leaf (a split, not done); 2 had a RANSAC sphere the
//!    line-of-sight test rejected; 3 were below the inlier minimum (20–32 points in clusters of
//!    269 and 341, where the fraction rule asks 40, and one 21-point cluster whose best sphere
//!    kept 19); 1 lay in a 3 920-point cluster no uniform sample fitted within the radius
//!    bounds (`fruit::multi`'s local proposals, measured and not adopted); 1 had its nearest
//!    candidate 0.57 r away.
//!
//! 10. **Where the 28 missed apples of seeds 1000 and 2000 were lost** (session 15, after step
//!     9; `fruits --scenes 8 --seed S --min-points 30 --breakdown-scenes 0 --model
//!     models/default.json --diagnose`, whose `CAND` lines now name the apple a candidate lies
//!     on and whether a fruit matched it; 396 of 407 and 378 of 395 found, 14 and 11 false
//!     positives): 11 had a candidate within r/2 that the rules rejected (9 by the shell
//!     colour, 2 by the chroma); 5 had fewer than 20 points of the fruit colour; 5 had their
//!     fruit-coloured points in fragments no cluster held; 3 lay in first-pass clusters that
//!     gave no fruit (19 points of a 21-point cluster, a pure 33-point cluster, 20 points of a
//!     269-point cluster, where the fraction rule asks 40); 2 were under a sphere on something
//!     else (14 of an apple's 32 points in its neighbour's sphere of 302 inliers; a sphere over
//!     an apple and 14 leaf points, its centre 0.70 r away); 1 lay in a 3 920-point cluster;
//!     1 had its nearest candidate 0.57 r away. **Measured and left out**:
//!     - *A cue for the shell-colour rule*: its rejected candidates were 9 on missed apples
//!       against 178 on no apple, and no statistic of the evidence separated them (shell
//!       colour, its shortfall, the shell points per inlier, roundness, visible fraction,
//!       facing share, chroma, the curvatures and their errors, inliers, depth all overlap):
//!       a shortfall of at most 0.2 keeps 9 against 15; with every inlier facing the sensor
//!       and κ_min ≥ −1, 9 against 9, and with 0.4 ≤ κ_max ≤ 2.5 too, 9 against 7; the
//!       curvatures within 2 standard errors of a sphere's, 7 against 9. Every such rule
//!       adds about as many false positives as apples, so the rule is as it was.
//!     - *The classifier's apple points as candidate points* (counted as fruit colour for the
//!       candidates and their shells): all the unexplained ones, apples found 396 → 393 /
//!       378 → 379, false positives 14 → 16 / 11 → 10; only those of first-pass clusters that
//!       gave no fruit, 396 → 395 / 378 → 378, 14 → 16 / 11 → 11 (the pure 33-point cluster
//!       found, others lost: the classifier's dull apple points lower a candidate's chroma
//!       below [`ChromaParams::min`]).
//!     - *The fraction rule over the points a cluster has left* (`fruit::multi`: n_min
//!       recomputed after every sphere, so that a small apple beside a large one needs 0.2 of
//!       what is left): 396 → 396 / 378 → 379, false positives 14 → 14 / 11 → 14.
//!     - *The small-apple step's clusters at 25 mm* (not the first pass's 12.5 mm), to join
//!       the fragments of a sliver seen through leaves: 396 → 395 / 378 → 376, false
//!       positives 14 → 18 / 11 → 12.
//! 11. **Two touching apples under one sphere** (session 15, issue 7 item 2;
//!     [`RecallParams::two_sphere`], [`crate::fruit::multi::split_two`]): a first-pass fruit
//!     larger than the typical radius r̃ by more than two standard deviations of a 5 % size
//!     prior ([`SPLIT_PRIOR_SD`]) has its inliers fitted with two spheres of radius within
//!     ±15 % of r̃ (RANSAC, then RANSAC on what the first leaves), and is replaced by the two
//!     (refined, each passing the line-of-sight test, neither a duplicate of another fruit)
//!     when the pair's penalised log-likelihood beats the one sphere's (residuals truncated at
//!     τ, each radius under the prior, the BIC penalty 2 ln n for the four more parameters).
//!     No threshold was tuned. On seeds 1000 and 2000 (the command of step 10, with and
//!     without `--no-two-sphere`) 12 of the fruits reported lay above that size and none was
//!     split: the tables came out identical (the size step, [`super::fruit_size`], already refits the
//!     spheres above 1.2 r̃ with the radius bounded, the extraction finding more than one).
//!     Held out (seeds 10000 and 11000, 8 scenes each, the same binary, `--no-two-sphere` →
//!     on, run once): identical tables, 356 of 377 and 353 of 374 apples found at 0.8–2 m
//!     (front-lit 93.3 / 96.3 %, back-lit 95.6 / 92.4 %, occluded < 50 % 99.1 / 98.6 %,
//!     more than 50 % 87.3 / 89.2 %), false positives 14 and 8. Its cost was not timed on its
//!     own (it runs on the few oversized fruits only). The step stays on: it is the issue's
//!     hypothesis for two fruits under one sphere, with no tuned threshold, and its unit tests
//!     show it splits two touching apples and leaves one apple alone.
//!
//! 12. **The learned verifier** (session 16; [`RecallParams::verifier`],
//!     [`super::fruit_verifier`], on by default): the rules above judge one statistic at a
//!     time, and every statistic of the true candidates they rejected overlapped the false
//!     ones (step 10). A random forest on 35 observables of each candidate
//!     ([`super::fruit_verifier::FEATURE_NAMES`]: the rules' statistics, inliers, RMS, radius,
//!     visible fraction, range, the inliers' colour spread and brightness, the depth and colour
//!     of the ring of scan points around the silhouette, the occluders over it, the nearest
//!     fruit) accepts the candidates of the main and the small-apple step by its score
//!     (≥ 0.4), and a second forest drops the first-pass fruits the rules keep when it scores
//!     them below 0.1 (their points are offered again). Trained on the candidates of 48
//!     synthetic scenes from seed 20000, labelled by the truth (a candidate is true on an
//!     apple no first-pass fruit found); the 24 validation scenes from seed 30000 gave, on
//!     their 1 099 recall candidates (308 true), rules 270 true / 19 false against 296 / 26 at
//!     0.4 (290 / 19 at 0.48, the validation's own choice at the rules' false count), and on
//!     the first-pass fruits the rules keep (1 173 true, 47 false) 8 false and no true one
//!     below 0.1 (33 false and 1 true below 0.425, the validation's choice weighing a true one
//!     as 3 false). Chosen on the tuning seeds (`fruits --scenes 8 --seed S --min-points 30
//!     --breakdown-scenes 0 --model models/default.json --verifier V --verifier-thresholds
//!     R,F`), apples found at 0.8–2 m / false positives, seeds 1000 + 2000: the rules
//!     (`--no-verifier`) 396 + 378 / 15 + 11; 0.48 + off 396 + 380 / 16 + 10; 0.48 + 0.1
//!     396 + 380 / 15 + 7; 0.48 + 0.425 395 + 377 / 7 + 5 (the first-pass stage dropped 4
//!     true apples of 45–87 inliers); **0.4 + 0.1 396 + 384 / 16 + 8** (seed 2000 front-lit
//!     93.5 → 95.1 %, back-lit 97.6 → 99.0 %, over 50 % occluded 90.1 → 93.6 %). Held out
//!     once (seeds 12000 / 13000, 8 scenes each, the same binary, `--no-verifier` → on):
//!     found 372 → 378 of 390 and 464 → 476 of 485; false positives 16 → 16 and 13 → 11;
//!     recognition front-lit 94.5 → 97.5 / 93.4 → 97.6 %, back-lit 96.0 → 96.5 / 99.0 →
//!     99.0 %, occluded < 50 % 100 → 100 / 99.3 → 100 %, > 50 % 88.0 → 92.0 / 90.2 → 95.4 %;
//!     mean position error front-lit 2.67 → 2.77 / 3.18 → 3.25 mm, back-lit 3.26 → 3.27 /
//!     2.64 → 2.64 mm, > 50 % 4.04 → 4.12 / 3.88 → 3.94 mm (harder apples found), radius
//!     front-lit 1.10 → 1.15 / 1.19 → 1.17 mm, > 50 % 1.44 → 1.51 / 1.46 → 1.42 mm. The
//!     rules are still evaluated and reported ([`RecallCandidate::rules_accepted`]); a
//!     candidate the rules accept and the verifier rejects says `"verifier"`
//!     ([`RecallCandidate::rejected_by`]).
//!     **Cost**: the recall stage, scenes 0–3 of seed 1000 (`--diagnose` prints `STAGE
//!     recall`), two alternating runs each under a load of about 5 on 2 cores: mean 92.9 ms
//!     per scene with the verifier against 78.5 ms without (features, two forests, and the
//!     candidates on the points of dropped first-pass fruits); `fit_scan_fruits`, what issue
//!     7 item 6 times, is not touched.
//!     **Where the 22 apples still missed on seeds 1000 and 2000 were lost** (`--diagnose`,
//!     `MISS` and `CAND` lines): 5 had a candidate within r/2 that the verifier scored 0.04–0.32
//!     (the rules reject them too: 4 by the shell colour, 1 by the chroma); 5 had fewer than 20
//!     fruit-coloured points; 5 had 22–28 fruit-coloured points in fragments no cluster held;
//!     4 lay in first-pass clusters that gave no sphere (19 of 21, 33 of 33, 32 of 341 and 20
//!     of 269 points); 1 in a 3 920-point cluster; 1 under a sphere 0.70 r away; 1 had its
//!     nearest candidate 0.57 r away. What would catch the fragments and the sparse ones was
//!     not measured.
//!
//! 13. **Fragment groups** (session 17; [`SmallParams::fragments`],
//!     [`super::fruit_fragments`], on by default): the same 22 misses, re-tallied on the
//!     session-16 head (`fruits --scenes 8 --seed S --min-points 30 --breakdown-scenes 0
//!     --model models/default.json --diagnose`, whose `MISSFRAG` lines give each missed
//!     apple's candidate points as 12.5 mm fragments and the candidate-point clusters at 25
//!     and 40 mm holding them): 5 scored 0.04–0.32 by the verifier, 5 with fewer than 20
//!     fruit-coloured points, 5 with 22–28 in fragments, 4 in first-pass clusters without a
//!     sphere, 3 others; but 11 of the 22 had their candidate points in fragments of 1–17
//!     points that mostly formed one nearly pure cluster at 25 mm (20 of 21, 25 of 31, 26 of
//!     46, 17 of 17, 16 of 16, 14 of 14 points). After the small step, its fragments no sphere
//!     came from are joined at 25 mm, and the groups of two or more fragments are fitted and
//!     judged as the step's clusters, with an inlier minimum of 12. The verifier was retrained
//!     with the groups' candidates among its training candidates (`fruits --train-verifier
//!     models/verifier.json --train-scenes 48 --train-extra 24 --val-scenes 24`: 48 scenes
//!     from seed 20000 and 24 from seed 50000, validation 24 from seed 30000; thresholds kept
//!     at 0.4 and 0.1). Validation: 1 546 recall candidates (371 true), the rules accept 315
//!     true and 25 false, the verifier at 0.4 351 and 32; the first-pass stage drops 17 of the
//!     46 false first-pass fruits the rules keep and no true one. Tuning seeds 1000 + 2000
//!     (the command above; apples found at 0.8–2 m / false positives): session-16 verifier,
//!     no groups 396 + 384 / 16 + 8; the groups at 25 mm with 15 inliers, old verifier
//!     397 + 387 / 24 + 9 (the verifier had never seen such candidates: 9 of its 26 accepted
//!     ones were on no apple); retrained verifier (groups at 15 inliers among its training
//!     candidates) without the groups 396 + 383 / 13 + 8, with them at 15 inliers 397 + 387 /
//!     17 + 8, at 12 inliers 398 + 390 / 17 + 11, joined at 40 mm (15 inliers) 396 + 386 /
//!     15 + 8; **the shipped pair** (verifier retrained with the groups at 12 inliers, the
//!     groups at 25 mm and 12 inliers) **398 + 389 / 17 + 11**: recognition front-lit 96.9 →
//!     97.7 / 95.1 → 97.8 %, back-lit 97.9 → 97.9 / 99.0 → 99.0 %, over 50 % occluded 93.6 →
//!     94.7 / 93.6 → 96.5 %; mean position front-lit 2.63 → 2.65 / 2.37 → 2.48 mm, over
//!     50 % occluded 3.41 → 3.43 / 3.45 → 3.53 mm (harder apples found).
//!     Held out once (seeds 14000 / 15000, 8 scenes each, the same binary, `--fragments off
//!     --verifier` the session-16 file → the defaults): found 470 → 473 of 487 and 453 → 463
//!     of 476, false positives 31 → 31 and 13 → 14; recognition front-lit 97.8 → 98.2 / 94.8
//!     → 97.4 %, back-lit 94.8 → 95.8 / 95.4 → 97.2 %, occluded < 50 % 100 → 100 / 100 →
//!     100 %, over 50 % 91.8 → 93.3 / 88.3 → 93.4 %; mean position front-lit 2.60 → 2.60 /
//!     2.56 → 2.59 mm, back-lit 2.81 → 2.91 / 2.94 → 2.97 mm, occluded < 50 % 1.88 → 1.88 /
//!     2.37 → 2.37 mm, over 50 % 3.86 → 3.95 / 3.46 → 3.49 mm (harder apples found); radius
//!     within 0.01 mm in every column.
//!     **Cost** (scenes 0–3 of seed 1000, `--diagnose`, whose `STAGE recall` line now gives
//!     the fragment round's own wall time, [`RecallResult::fragment_seconds`]; two
//!     alternating runs each, `--fragments off` → on, the same binary and verifier, under a
//!     load of 5–7 on 2 cores): the recall stage 137.9 / 125.6 → 194.0 / 198.6 ms per scene,
//!     of which the fragment round 35.0 / 44.0 ms (18–63 ms a scene): not small. Most of it
//!     was the grouping itself (a temporary timer, one run: 14–32 ms of the round, the fits
//!     4–7 ms, the judging about 1 ms), whose 25 mm join ran over every free candidate point;
//!     it now joins the fragments of at most 120 points alone and drops the groups within the
//!     join tolerance of a larger one (the same groups: the tables, `CAND`, `MISS`, `FP` and
//!     `DROP` lines of the tuning seeds came out identical). After that, under a load of about
//!     3 (two alternating runs each, the same scenes): the round 18.0 / 21.2 → 15.4 / 12.9 ms
//!     per scene; the recall stage 80.9 / 78.5 ms per scene off and 86.3 / 94.3 ms on in one
//!     set of alternating runs, 63.5–70.7 ms on in the next (load 2.5–3.3: the run-to-run
//!     spread is as large as the difference). `fit_scan_fruits`, what issue 7 item 6 times,
//!     is not touched.
//!     **Still missed on the tuning seeds** (9 + 6, `--diagnose`): 8 had a candidate within
//!     r/2 that the verifier scored 0.04–0.38 (two of them fragment groups; one, scored 0.38,
//!     an apple the session-16 verifier accepted); 2 had 10 and 14 fruit-coloured points; 2
//!     lay in first-pass clusters of 341 and 269 points (32 and 20 of them its own) whose
//!     other candidate points a neighbour's sphere explains; 1 in a 3 920-point cluster; 1
//!     under a sphere 0.68 r away; 1 had its nearest candidate 0.57 r away.
//!
//! The classifier's labels of the candidates' points are reported ([`CandidateEvidence`]) but
//! not used: on the fruits experiment almost every candidate, apple, post or twig, lies in
//! segments it called leaf, and the one rescued apple it called branch was a true apple.
//!
//! The pass is [`recall_fruits`]; `pipeline::fruits::find_fruits` runs it by default on the
//! model path ([`super::fruits::FruitOptions::recall`]).

use serde::Serialize;

use super::fruit_fragments::{FragmentParams, fragment_groups};
use super::fruit_shape::{ShapeEvidence, ShapeParams, shape_evidence};
use super::fruit_verifier::{CandidateView, ScanArrays, ScanContext, Verifier, candidate_features};
use super::predict::ScenePrediction;
use crate::class::Class;
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::filter::{PassThrough, pass_through};
use crate::fruit::{
    LocateParams, LocatedFruit, SightIndex, Sphere, cluster_points, locate_fruits_with_sight,
};
use crate::search::{NeighborIndex, Search};
use crate::segment::{ColorThresholdParams, color_threshold, colors_u8};

/// Settings of [`recall_fruits`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecallParams {
    /// Where the R − G threshold falls between the classifier's apple and leaf medians
    /// (0 = the leaf median, 1 = the apple median). Default 0.5.
    pub colour_split: f64,
    /// The fallback threshold when the classifier labelled no apple or no leaf point (Otsu
    /// on R − G by default, §3.3).
    pub fallback: ColorThresholdParams,
    /// Half-width of the shell (metres) in which the scan points around a candidate sphere are
    /// counted. Default 0.008 (about 2σ of the depth noise at 1.6 m).
    pub shell: f64,
    /// A candidate is kept when at least this share of its shell points (on the side facing
    /// the sensor) have the fruit colour. Default 0.6.
    pub min_shell_colour: f64,
    /// A candidate is kept only when its inliers are at least this share of the candidate points
    /// of its cluster: a fruit-coloured surface much larger than a fruit (a post, the trunk, a
    /// patch of soil) yields spheres that explain little of it. Default 0.3.
    pub min_cluster_share: f64,
    /// The step for small, mostly hidden apples ([`SmallParams`]); `None` leaves it out.
    pub small: Option<SmallParams>,
    /// The shape rules ([`super::fruit_shape`]): first-pass fruits on a surface curved one way
    /// only (a branch, the trunk) and without the fruit colour around them are dropped
    /// ([`RecallResult::dropped_first`]), and a candidate's shell-colour minimum follows its
    /// curvature. `None` leaves them out.
    pub shape: Option<ShapeParams>,
    /// The chromatic-redness rules ([`ChromaParams`], module docs, step 7): candidates as red
    /// as the scan's apples need less fruit colour around them, candidates far less red are
    /// rejected. `None` leaves them out.
    pub chroma: Option<ChromaParams>,
    /// The points of the first-pass fruits the shape rules drop are candidate points again
    /// (not explained by the dropped sphere), and a candidate near a dropped fruit is not its
    /// duplicate (module docs, step 7). Default true.
    pub reoffer_dropped: bool,
    /// **Front-facing proposals** (module docs, step 9): a candidate sphere with fewer than this
    /// share of its inliers on its half facing the sensor (a sphere bulging away from it,
    /// fitted to the far side of a cap) is proposed again with the radius fixed
    /// ([`super::fruit_fixed::fit_fixed_radius`], from a start behind the points) and replaced
    /// by that fit when it holds the step's inlier minimum and passes the line-of-sight test.
    /// `None` leaves them out. Default `Some(0.5)`.
    pub front_facing: Option<f64>,
    /// **Two touching apples under one sphere** (module docs, step 11; issue 7 item 2), when
    /// the scan has a typical radius: a first-pass fruit larger than the typical radius by
    /// more than two standard deviations of the split's size prior ([`SPLIT_PRIOR_SD`]) has
    /// its inliers tested against two spheres of about the typical radius
    /// ([`crate::fruit::multi::split_two`], a penalised likelihood) and is replaced by them
    /// when they explain its points clearly better. Default true.
    pub two_sphere: bool,
    /// **The learned verifier** (module docs, step 12; [`super::fruit_verifier`]): when set,
    /// a candidate of the main and the small-apple step is accepted by the verifier's score
    /// on its features ([`super::fruit_verifier::candidate_features`]) instead of the rules
    /// above (which are still evaluated and reported, [`RecallCandidate::rules_accepted`]),
    /// and a first-pass fruit the rules keep is dropped when its first-pass stage scores it
    /// below that stage's threshold. `None`: the rules decide. Default: the embedded verifier
    /// ([`Verifier::embedded`], `models/verifier.json`).
    pub verifier: Option<&'static Verifier>,
}

/// The relative standard deviation of the radius prior of the two-sphere test
/// ([`RecallParams::two_sphere`]): a cultivar's caliper spread is about 5 %.
pub const SPLIT_PRIOR_SD: f64 = 0.05;

/// The chromatic-redness rules of the recall pass (module docs, step 7), on the inliers' mean
/// (R − G)/(R + G + B) ([`CandidateEvidence::chroma`]) relative to the median of the points the
/// classifier labelled apple ([`RecallResult::chroma_medians`], the scan's own apple colour;
/// the rules need such points).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChromaParams {
    /// A candidate whose chroma reaches this share of the apple median is apple-red.
    /// Default 0.8.
    pub red: f64,
    /// An apple-red candidate of the main step needs only this shell colour (when lower than
    /// what the step and the shape rules ask). Default 0.45.
    pub red_shell_colour: f64,
    /// The same for the small-apple step ([`SmallParams`]). Default 0.6.
    pub red_small_shell_colour: f64,
    /// A candidate whose chroma is below this share of the apple median is rejected. Default
    /// 0.6.
    pub min: f64,
    /// The apple-red minimum is not for a candidate the shape rules judge flat with a settled
    /// curvature (module docs, step 8): one of at least
    /// [`ShapeParams::flat_min_inliers`] inliers, not doubly curved, whose smaller curvature
    /// has a standard error below this ([`ShapeParams::settled_flat`]); a red branch is as red
    /// as an apple, and its surface, unlike a sliver's, says it is no apple. `None`: the
    /// apple-red minimum for every apple-red candidate (session 12). Default `Some(0.3)` (the
    /// curvature threshold [`ShapeParams::curved`] itself: a smaller error settles the
    /// question).
    pub flat_se: Option<f64>,
    /// **Leaf-coloured first-pass fruits** (module docs, step 8): a first-pass fruit whose
    /// inliers' chroma lies below this share of the way from the median chroma of the
    /// classifier's leaf points to that of its apple points is dropped (reported in
    /// [`RecallResult::dropped`] with [`RecallCandidate::colour_ok`] false): a sphere on points
    /// of a leaf the classifier labelled apple. `None` leaves the rule out. Default
    /// `Some(0.3)`.
    pub first_split: Option<f64>,
    /// The rule above needs the two medians at least this far apart (chroma units), so that
    /// it stays out on a scan whose apples are as green as its leaves. Default 0.05.
    pub first_min_separation: f64,
}

impl Default for ChromaParams {
    fn default() -> Self {
        ChromaParams {
            red: 0.8,
            red_shell_colour: 0.45,
            red_small_shell_colour: 0.6,
            min: 0.6,
            flat_se: Some(0.3),
            first_split: Some(0.3),
            first_min_separation: 0.05,
        }
    }
}

impl ChromaParams {
    /// Checks the ranges: the shell colours and `first_split` in [0, 1], `red` and `min`
    /// finite and not negative, `min` ≤ `red`, `flat_se` and `first_min_separation` finite
    /// and not negative.
    pub fn validate(&self) -> Result<()> {
        check_shares(
            "recall chroma",
            &[
                ("red_shell_colour", self.red_shell_colour),
                ("red_small_shell_colour", self.red_small_shell_colour),
                ("first_split", self.first_split.unwrap_or(0.0)),
            ],
        )?;
        for (name, v) in [
            ("flat_se", self.flat_se.unwrap_or(0.0)),
            ("first_min_separation", self.first_min_separation),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::InvalidParameter(format!(
                    "recall chroma {name} must be finite and not negative, got {v}"
                )));
            }
        }
        if !(self.red.is_finite()
            && self.min.is_finite()
            && 0.0 <= self.min
            && self.min <= self.red)
        {
            return Err(Error::InvalidParameter(format!(
                "recall chroma needs finite 0 <= min <= red, got {} and {}",
                self.min, self.red
            )));
        }
        Ok(())
    }
}

/// The recall pass's step for small, mostly hidden apples: the fruit-coloured points no sphere
/// explains, in clusters too small for the first two fits (an apple seen through leaves
/// returns 20–50 points, of which a 5 mm shell at 1.8 m keeps fewer than the 20 inliers the
/// first pass asks for). They are refitted with a lower inlier minimum, a wider shell and the
/// radius held near the scan's typical radius r̃, and confirmed more strictly than the other
/// candidates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmallParams {
    /// Smallest cluster (points). Default 12.
    pub min_points: usize,
    /// Largest cluster (points): larger ones had their fit in the main step. Default 120.
    pub max_points: usize,
    /// Inlier minimum of a sphere. Default 15.
    pub min_inliers: usize,
    /// RANSAC inlier threshold τ (metres). Default 0.008.
    pub threshold: f64,
    /// Radius bounds: r̃·(1 − band) … r̃·(1 + band). Default 0.15.
    pub band: f64,
    /// Shell-colour minimum (stricter than [`RecallParams::min_shell_colour`]). Default 0.7
    /// (0.8 before session 13, module docs step 8).
    pub min_shell_colour: f64,
    /// Cluster-share minimum (stricter than [`RecallParams::min_cluster_share`]). Default 0.6.
    pub min_cluster_share: f64,
    /// A cluster RANSAC gives no sphere is fitted with the radius fixed at the typical one
    /// ([`super::fruit_fixed`]); the sphere must keep `min_inliers` within `threshold` and
    /// pass the line-of-sight test. Default true.
    pub fixed_radius: bool,
    /// **The fragment round** ([`super::fruit_fragments`], session 17): after the step, the
    /// 12.5 mm fragments of its points that no sphere came from are joined at a wider
    /// tolerance and the groups of two or more fragments fitted and judged as the step's
    /// clusters (module docs, step 13). `None` leaves it out. Default
    /// `Some(FragmentParams::default())` (joined at 25 mm, 12 inliers).
    pub fragments: Option<FragmentParams>,
}

impl Default for SmallParams {
    fn default() -> Self {
        SmallParams {
            min_points: 12,
            max_points: 120,
            min_inliers: 15,
            threshold: 0.008,
            band: 0.15,
            min_shell_colour: 0.7,
            min_cluster_share: 0.6,
            fixed_radius: true,
            fragments: Some(FragmentParams::default()),
        }
    }
}

/// An error naming `what` and the first of `shares` that is not a finite number in [0, 1].
pub(super) fn check_shares(what: &str, shares: &[(&str, f64)]) -> Result<()> {
    match shares
        .iter()
        .find(|(_, v)| !(v.is_finite() && (0.0..=1.0).contains(v)))
    {
        Some((name, v)) => Err(Error::InvalidParameter(format!(
            "{what} {name} must lie in [0, 1], got {v}"
        ))),
        None => Ok(()),
    }
}

/// An error naming `what` and `name` unless `v` is finite and positive.
pub(super) fn check_positive(what: &str, name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter(format!(
            "{what} {name} must be positive, got {v}"
        )))
    }
}

impl SmallParams {
    /// Checks the ranges: `threshold` positive, `band` in (0, 1), the shares in [0, 1],
    /// `min_inliers` at least 5 (a sphere needs more than 4 points), `min_points` ≤ `max_points`.
    pub fn validate(&self) -> Result<()> {
        check_shares(
            "recall small",
            &[
                ("min_shell_colour", self.min_shell_colour),
                ("min_cluster_share", self.min_cluster_share),
            ],
        )?;
        check_positive("recall small", "threshold", self.threshold)?;
        if !(self.band.is_finite() && self.band > 0.0 && self.band < 1.0) {
            return Err(Error::InvalidParameter(format!(
                "recall small band must lie in (0, 1), got {}",
                self.band
            )));
        }
        if let Some(fp) = &self.fragments {
            fp.validate()?;
        }
        if self.min_inliers < 5 || self.min_points > self.max_points {
            return Err(Error::InvalidParameter(format!(
                "recall small needs min_inliers >= 5 and min_points <= max_points, got {}, {} and {}",
                self.min_inliers, self.min_points, self.max_points
            )));
        }
        Ok(())
    }
}

impl Default for RecallParams {
    fn default() -> Self {
        RecallParams {
            colour_split: 0.5,
            fallback: ColorThresholdParams::default(),
            shell: 0.008,
            min_shell_colour: 0.6,
            min_cluster_share: 0.3,
            small: Some(SmallParams::default()),
            shape: Some(ShapeParams::default()),
            chroma: Some(ChromaParams::default()),
            reoffer_dropped: true,
            front_facing: Some(0.5),
            two_sphere: true,
            // The embedded verifier (a unit test checks that it decodes).
            verifier: Verifier::embedded().ok(),
        }
    }
}

impl RecallParams {
    /// Checks the ranges: `colour_split`, `min_shell_colour` and `min_cluster_share` in [0, 1],
    /// `shell` finite and positive, the sub-settings'.
    pub fn validate(&self) -> Result<()> {
        check_shares(
            "recall",
            &[
                ("colour_split", self.colour_split),
                ("min_shell_colour", self.min_shell_colour),
                ("min_cluster_share", self.min_cluster_share),
                ("front_facing", self.front_facing.unwrap_or(0.0)),
            ],
        )?;
        check_positive("recall", "shell", self.shell)?;
        if let Some(c) = &self.chroma {
            c.validate()?;
        }
        if let Some(sp) = &self.small {
            sp.validate()?;
        }
        if let Some(sh) = &self.shape {
            sh.validate()?;
        }
        Ok(())
    }
}

/// What the scan says about one candidate sphere of the second pass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CandidateEvidence {
    /// Inliers of the fitted sphere.
    pub inliers: usize,
    /// Share of the inliers by the classifier's label: apple, branch, leaf, other.
    pub class_share: [f64; 4],
    /// Scan points within [`RecallParams::shell`] of the sphere on its sensor-facing half.
    pub shell_points: usize,
    /// Share of those with the fruit colour (R − G above the threshold).
    pub shell_colour: f64,
    /// Mean R − G of the inliers (u8 units).
    pub mean_rg: f64,
    /// Mean chromatic redness (R − G)/(R + G + B) of the inliers: R − G with the brightness
    /// divided out, so that it does not fall with the light as R − G does.
    pub chroma: f64,
    /// Roundness of the inliers seen from the sensor: the ratio of the smaller to the larger
    /// standard deviation of their positions projected on the plane perpendicular to the ray
    /// through the centre (about 1 for the disc of a visible cap, small for the band a sphere
    /// cuts out of a post or a branch of the same radius).
    pub roundness: f64,
    /// Inliers as a share of the candidate points of the clusters the sphere was found in.
    pub cluster_share: f64,
    /// The curvature of the inliers' surface ([`super::fruit_shape::shape_evidence`]).
    pub shape: ShapeEvidence,
}

/// One candidate of the second pass, kept or not.
#[derive(Debug, Clone, PartialEq)]
pub struct RecallCandidate {
    /// The located fruit (indices into the scan).
    pub fruit: LocatedFruit,
    /// The evidence it was judged on.
    pub evidence: CandidateEvidence,
    /// Whether [`RecallParams`] keep it.
    pub accepted: bool,
    /// Found by the small-apple step ([`SmallParams`]).
    pub small: bool,
    /// Found by the small-apple step's fragment round ([`SmallParams::fragments`]; `small` is
    /// set too).
    pub fragment: bool,
    /// The shell-colour minimum it was judged against (the step's own, as the shape rules
    /// adjust it; [`super::fruit_shape::ShapeParams::shell_colour_needed`]).
    pub shell_needed: f64,
    /// The cluster-share minimum it was judged against.
    pub share_needed: f64,
    /// Whether its chroma passed [`ChromaParams::min`] (true without the rule).
    pub colour_ok: bool,
    /// Whether the hand-written rules accept it (equal to `accepted` without a verifier).
    pub rules_accepted: bool,
    /// Its verifier features ([`super::fruit_verifier::candidate_features`]; empty for the
    /// split spheres and the dropped first-pass fruits).
    pub features: Vec<f64>,
    /// The verifier's score, when [`RecallParams::verifier`] judged it.
    pub score: Option<f64>,
}

impl RecallCandidate {
    /// Which rule rejected it (for diagnostics): `None` when kept, else `"chroma"`,
    /// `"shell-colour"`, `"cluster-share"` or `"both"` (the last two); `"verifier"` for one the
    /// rules accept and the verifier rejects (or a first-pass fruit its first-pass stage
    /// drops); `"dropped"` for a
    /// first-pass fruit the shape rules drop ([`RecallResult::dropped`]).
    pub fn rejected_by(&self) -> Option<&'static str> {
        if self.accepted {
            return None;
        }
        if self.rules_accepted {
            return Some("verifier");
        }
        if !self.colour_ok {
            return Some("chroma");
        }
        let colour = self.evidence.shell_colour < self.shell_needed;
        let share = self.evidence.cluster_share < self.share_needed;
        Some(match (colour, share) {
            (true, true) => "both",
            (true, false) => "shell-colour",
            (false, true) => "cluster-share",
            (false, false) => "dropped",
        })
    }
}

/// Result of [`recall_fruits`].
#[derive(Debug, Clone, PartialEq)]
pub struct RecallResult {
    /// The R − G threshold (u8 units; fruit colour iff R − G > threshold).
    pub threshold: f64,
    /// Whether the threshold came from the classifier's labels (false: the fallback).
    pub learned: bool,
    /// Candidate points (rows of the scan), ascending.
    pub candidate_points: Vec<usize>,
    /// Every candidate sphere that is not a duplicate of a first-pass fruit, in locate order.
    pub candidates: Vec<RecallCandidate>,
    /// Median R − G of the points the classifier labelled apple and leaf, when it labelled any.
    pub medians: (Option<f64>, Option<f64>),
    /// The same for the chromatic redness ([`CandidateEvidence::chroma`]).
    pub chroma_medians: (Option<f64>, Option<f64>),
    /// The first-pass fruits (indices into the `first` given to [`recall_fruits`]) the shape
    /// rules ([`RecallParams::shape`]) judge branch spheres or the chroma rule
    /// ([`ChromaParams::first_split`]) judges leaf-coloured, ascending; the caller drops them.
    pub dropped_first: Vec<usize>,
    /// The dropped first-pass fruits with their evidence, in the order of `dropped_first`.
    pub dropped: Vec<RecallCandidate>,
    /// The chroma below which a first-pass fruit is dropped as leaf-coloured
    /// ([`ChromaParams::first_split`]), when the rule ran.
    pub first_chroma_min: Option<f64>,
    /// The verifier features of every first-pass fruit given to [`recall_fruits`] (in its
    /// order; empty when neither the shape nor the chroma rules ran).
    pub first_features: Vec<Vec<f64>>,
    /// Wall time of the small-apple step's fragment round ([`SmallParams::fragments`]; 0
    /// when it did not run), seconds.
    pub fragment_seconds: f64,
}

impl RecallResult {
    /// The accepted fruits, in order.
    pub fn accepted(&self) -> impl Iterator<Item = &LocatedFruit> {
        self.candidates
            .iter()
            .filter(|c| c.accepted)
            .map(|c| &c.fruit)
    }
}

/// The median chromatic redness of the points `labels` (one class id per colour) calls apple
/// and of those it calls leaf, each `None` when there is none.
pub fn chroma_medians(colors: &[[f64; 3]], labels: &[i32]) -> (Option<f64>, Option<f64>) {
    let of = |c: Class| {
        median_of(
            colors
                .iter()
                .zip(labels)
                .filter(|(_, l)| **l == c.id())
                .map(|(col, _)| chroma_of(col))
                .collect(),
        )
    };
    (of(Class::Apple), of(Class::Leaf))
}

/// The median of `v` (the upper one of an even count), `None` when it is empty.
pub(crate) fn median_of(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// The second pass (module docs): candidate spheres on the fruit-coloured points the first-pass
/// fruits `first` do not explain, judged by the scan around them. `cloud` is the scan in metres
/// with colours, `pred` the classifier's prediction on it, `viewpoint` the sensor, `locate`
/// the sphere settings of the first pass, `depth` the model's depth pass-through, if any (when
/// it keeps no point, as on a cloud not in the sensor frame, it is ignored, as the prediction
/// ignores it), `sight` the first pass's line-of-sight index of `cloud`, if the caller has one
/// (see [`locate_fruits_with_sight`]).
///
/// Errors on a cloud without colours, a prediction of another length, or invalid parameters.
#[allow(clippy::too_many_arguments)]
pub fn recall_fruits(
    cloud: &PointCloud,
    index: &NeighborIndex,
    pred: &ScenePrediction,
    first: &[LocatedFruit],
    viewpoint: [f64; 3],
    locate: &LocateParams,
    depth: Option<&PassThrough>,
    sight: Option<&SightIndex>,
    typical: Option<f64>,
    params: &RecallParams,
) -> Result<RecallResult> {
    params.validate()?;
    let n = cloud.len();
    if pred.labels.len() != n || pred.point_segments.len() != n {
        return Err(Error::InvalidInput(format!(
            "the prediction has {} labels for a cloud of {n} points",
            pred.labels.len()
        )));
    }
    let rgb = colors_u8(cloud, "fruit recall")?;
    let rg: Vec<f64> = rgb
        .iter()
        .map(|c| f64::from(c[0]) - f64::from(c[1]))
        .collect();
    let of_class = |c: Class| -> Vec<f64> {
        (0..n)
            .filter(|&i| pred.labels[i] == c.id())
            .map(|i| rg[i])
            .collect()
    };
    let medians = (
        median_of(of_class(Class::Apple)),
        median_of(of_class(Class::Leaf)),
    );
    let chroma_medians = cloud
        .colors
        .as_deref()
        .map_or((None, None), |c| chroma_medians(c, &pred.labels));
    let (threshold, learned) = match medians {
        (Some(a), Some(l)) if a > l => (l + params.colour_split * (a - l), true),
        _ => (color_threshold(cloud, &params.fallback)?.threshold, false),
    };
    let fruit_colour: Vec<bool> = rg.iter().map(|&d| d > threshold).collect();
    let first_chroma_min = params
        .chroma
        .and_then(|cp| match (cp.first_split, chroma_medians) {
            (Some(split), (Some(a), Some(l))) if a - l >= cp.first_min_separation => {
                Some(l + split * (a - l))
            }
            _ => None,
        });
    let ctx = ScanContext {
        viewpoint,
        typical,
        threshold,
        chroma_medians,
        apple_brightness: cloud.colors.as_deref().and_then(|c| {
            median_of(
                c.iter()
                    .zip(&pred.labels)
                    .filter(|(_, l)| **l == Class::Apple.id())
                    .map(|(col, _)| col[0] + col[1] + col[2])
                    .collect(),
            )
        }),
    };
    let arrays = ScanArrays {
        positions: &cloud.positions,
        colors: cloud.colors.as_deref().unwrap_or(&[]),
        fruit_colour: &fruit_colour,
        index,
    };
    let ev = EvidenceInputs {
        cloud,
        index,
        viewpoint,
        pred,
        rg: &rg,
        fruit_colour: &fruit_colour,
        params,
    };
    let mut nbuf = crate::search::NeighborBuf::new();
    let mut dropped_first = Vec::new();
    let mut dropped = Vec::new();
    let mut first_features = Vec::new();
    if params.shape.is_some() || first_chroma_min.is_some() || params.verifier.is_some() {
        let all_first: Vec<&LocatedFruit> = first.iter().collect();
        for (k, f) in first.iter().enumerate() {
            let e = ev.of(f);
            let view = CandidateView {
                fruit: f,
                evidence: &e,
                shell_needed: 0.0,
                small: false,
            };
            let x = candidate_features(&arrays, &view, &ctx, &all_first, &mut nbuf);
            let leaf_coloured = first_chroma_min.is_some_and(|m| e.chroma < m);
            let branch = params
                .shape
                .is_some_and(|sh| sh.drops_first(&e.shape, e.inliers, e.shell_colour));
            let (learned, score) = match params.verifier {
                Some(v) if !(leaf_coloured || branch) => v.drops_first(&x)?,
                _ => (false, None),
            };
            first_features.push(x.to_vec());
            if leaf_coloured || branch || learned {
                dropped_first.push(k);
                dropped.push(RecallCandidate {
                    fruit: f.clone(),
                    evidence: e,
                    accepted: false,
                    small: false,
                    fragment: false,
                    shell_needed: 0.0,
                    share_needed: 0.0,
                    colour_ok: !leaf_coloured,
                    // Kept by the rules, dropped by the verifier's first-pass stage.
                    rules_accepted: learned,
                    features: Vec::new(),
                    score,
                });
            }
        }
    }

    // Two touching apples under one sphere (step 11): the split first-pass fruit is dropped
    // (its points offered again) and the two spheres join the first pass's fruits here and the
    // accepted candidates for the caller.
    let mut split_fruits: Vec<LocatedFruit> = Vec::new();
    let mut split_ks: Vec<usize> = Vec::new();
    if let (true, Some(t)) = (params.two_sphere, typical) {
        let splits = split_first_pass(cloud, first, &dropped_first, viewpoint, locate, sight, t)?;
        for (k, two) in splits {
            let e = ev.of(&first[k]);
            dropped_first.push(k);
            split_ks.push(k);
            dropped.push(RecallCandidate {
                fruit: first[k].clone(),
                evidence: e,
                accepted: false,
                small: false,
                fragment: false,
                shell_needed: 0.0,
                share_needed: 0.0,
                colour_ok: true,
                rules_accepted: false,
                features: Vec::new(),
                score: None,
            });
            split_fruits.extend(two);
        }
        let mut order: Vec<usize> = (0..dropped_first.len()).collect();
        order.sort_by_key(|&j| dropped_first[j]);
        dropped_first = order.iter().map(|&j| dropped_first[j]).collect();
        dropped = order.iter().map(|&j| dropped[j].clone()).collect();
    }

    // Points the first pass explains: its inliers and everything inside its spheres' shells
    // (not those of the fruits the shape rules drop, with `reoffer_dropped`), and the split
    // spheres'.
    let kept_first: Vec<&LocatedFruit> = first
        .iter()
        .enumerate()
        .filter(|(k, _)| {
            !(dropped_first.contains(k) && (params.reoffer_dropped || split_ks.contains(k)))
        })
        .map(|(_, f)| f)
        .chain(split_fruits.iter())
        .collect();
    let first = &kept_first[..];
    let mut explained = vec![false; n];
    for f in first {
        for &i in &f.inliers {
            if i < n {
                explained[i] = true;
            }
        }
    }
    let mut buf = crate::search::NeighborBuf::new();
    for f in first {
        index.search_unsorted_into(
            &f.sphere.center,
            Search::Radius(f.sphere.radius + params.shell),
            &mut buf,
        );
        for &j in &buf.indices {
            explained[j] = true;
        }
    }
    let mut in_window = vec![true; n];
    if let Some(pt) = depth {
        let kept = pass_through(cloud, pt)?;
        if !kept.is_empty() {
            in_window.fill(false);
            for i in kept {
                in_window[i] = true;
            }
        }
    }
    let candidate_points: Vec<usize> = (0..n)
        .filter(|&i| fruit_colour[i] && !explained[i] && in_window[i])
        .collect();
    let clusters = cluster_points(&cloud.positions, &candidate_points, &locate.clusters)?;
    let found = locate_fruits_with_sight(&cloud.positions, &clusters, viewpoint, locate, sight)?;
    let found = match params.front_facing {
        Some(share) => front_facing(
            &cloud.positions,
            &clusters,
            found,
            viewpoint,
            locate,
            sight,
            typical,
            share,
        )?,
        None => found,
    };

    let judge = Judge {
        shape: params.shape,
        apple_chroma: chroma_medians.0.filter(|m| *m > 0.0),
        chroma: params.chroma,
        verifier: params.verifier,
        ctx,
    };
    let merge = locate.spheres.merge_factor;
    let mut candidates = Vec::new();
    for fruit in found {
        let s = fruit.sphere;
        if first
            .iter()
            .any(|f| Sphere::center_distance(&f.sphere, &s) < merge * (f.sphere.radius + s.radius))
        {
            continue;
        }
        let pool: usize = fruit.clusters.iter().map(|&c| clusters[c].len()).sum();
        let evidence = ev.of(&fruit);
        let c = judged(
            fruit,
            evidence,
            pool,
            &judge,
            (params.min_shell_colour, params.min_cluster_share),
            false,
        );
        candidates.push(verified(c, &arrays, &judge, first, &mut nbuf)?);
    }
    let mut fragment_seconds = 0.0;
    if let (Some(t), Some(sp)) = (typical, &params.small) {
        let (small, secs) = small_candidates(
            cloud,
            index,
            first,
            &candidates,
            &candidate_points,
            &clusters,
            viewpoint,
            locate,
            sight,
            t,
            &ev,
            params,
            sp,
            &judge,
            &arrays,
        )?;
        candidates.extend(small);
        fragment_seconds = secs;
    }
    // The split spheres are fruits the caller adds (accepted candidates of their own).
    for fruit in split_fruits {
        let pool = fruit.inliers.len();
        let evidence = ev.of(&fruit);
        let mut c = judged(fruit, evidence, pool, &judge, (0.0, 0.0), false);
        c.accepted = true;
        c.rules_accepted = true;
        c.colour_ok = true;
        candidates.push(c);
    }
    Ok(RecallResult {
        threshold,
        learned,
        candidate_points,
        candidates,
        medians,
        chroma_medians,
        dropped_first,
        dropped,
        first_chroma_min,
        first_features,
        fragment_seconds,
    })
}

/// The small-apple step ([`SmallParams`]): clusters of the candidate points that neither
/// candidate sphere of the main step explains (its inliers and what lies inside it), each
/// refitted with the small-apple settings and the radius held near `typical`, then the
/// fragment round ([`SmallParams::fragments`]). Returns the candidates and the fragment
/// round's wall time (seconds).
#[allow(clippy::too_many_arguments)]
fn small_candidates(
    cloud: &PointCloud,
    index: &NeighborIndex,
    first: &[&LocatedFruit],
    main: &[RecallCandidate],
    candidate_points: &[usize],
    main_clusters: &[Vec<usize>],
    viewpoint: [f64; 3],
    locate: &LocateParams,
    sight: Option<&SightIndex>,
    typical: f64,
    ev: &EvidenceInputs<'_>,
    params: &RecallParams,
    sp: &SmallParams,
    judge: &Judge,
    arrays: &ScanArrays<'_>,
) -> Result<(Vec<RecallCandidate>, f64)> {
    let n = cloud.len();
    let mut taken = vec![false; n];
    let mut buf = crate::search::NeighborBuf::new();
    for c in main {
        for &i in &c.fruit.inliers {
            taken[i] = true;
        }
        if c.accepted {
            index.search_unsorted_into(
                &c.fruit.sphere.center,
                Search::Radius(c.fruit.sphere.radius + params.shell),
                &mut buf,
            );
            for &j in &buf.indices {
                taken[j] = true;
            }
        }
    }
    // Clusters of the main step that gave a sphere were fitted already; so were the points in
    // them, whatever the sphere's fate.
    for c in main {
        for &k in &c.fruit.clusters {
            if let Some(cl) = main_clusters.get(k) {
                for &i in cl {
                    taken[i] = true;
                }
            }
        }
    }
    let rest: Vec<usize> = candidate_points
        .iter()
        .copied()
        .filter(|&i| !taken[i])
        .collect();
    let mut cp = locate.clusters;
    cp.min_size = sp.min_points;
    cp.max_size = sp.max_points.max(sp.min_points);
    let clusters = cluster_points(&cloud.positions, &rest, &cp)?;
    let lo = (typical * (1.0 - sp.band)).max(1e-6);
    let hi = typical * (1.0 + sp.band);
    let mut lp = *locate;
    lp.spheres.min_inliers = sp.min_inliers;
    lp.spheres.ransac.threshold = sp.threshold;
    lp.spheres.ransac.radius_min = lo;
    lp.spheres.ransac.radius_max = hi;
    lp.spheres.max_spheres_per_cluster = 2;
    let found = small_fits(cloud, &clusters, viewpoint, &lp, sight, typical, params, sp)?;
    // The clusters a sphere came from (the fragment round leaves their points alone).
    let mut used: Vec<&[usize]> = Vec::new();
    for f in &found {
        for &k in &f.clusters {
            if let Some(c) = clusters.get(k) {
                used.push(c);
            }
        }
    }
    let merge = locate.spheres.merge_factor;
    let mut out: Vec<RecallCandidate> = Vec::new();
    let mut push = |found: Vec<LocatedFruit>,
                    clusters: &[Vec<usize>],
                    fragment: bool,
                    out: &mut Vec<RecallCandidate>|
     -> Result<()> {
        for fruit in found {
            let s = fruit.sphere;
            let dup = |o: &Sphere| Sphere::center_distance(o, &s) < merge * (o.radius + s.radius);
            if first.iter().any(|f| dup(&f.sphere))
                || main.iter().any(|c| c.accepted && dup(&c.fruit.sphere))
                || out.iter().any(|c| c.accepted && dup(&c.fruit.sphere))
            {
                continue;
            }
            let pool: usize = fruit.clusters.iter().map(|&c| clusters[c].len()).sum();
            let evidence = ev.of(&fruit);
            let mut c = judged(
                fruit,
                evidence,
                pool,
                judge,
                (sp.min_shell_colour, sp.min_cluster_share),
                true,
            );
            c.fragment = fragment;
            out.push(verified(c, arrays, judge, first, &mut buf)?);
        }
        Ok(())
    };
    push(found, &clusters, false, &mut out)?;
    let t = std::time::Instant::now();
    // The fragment round (module `fruit_fragments`): the 12.5 mm fragments no sphere came
    // from, joined at a wider tolerance, fitted and judged as the step's clusters.
    if let Some(fp) = &sp.fragments {
        let groups = fragment_groups(
            &cloud.positions,
            &rest,
            &used,
            locate.clusters.tolerance,
            (sp.min_points, sp.max_points),
            fp,
        )?;
        if !groups.is_empty() {
            let mut lf = lp;
            lf.spheres.min_inliers = fp.min_inliers;
            let sf = SmallParams {
                min_inliers: fp.min_inliers,
                ..*sp
            };
            let found = small_fits(cloud, &groups, viewpoint, &lf, sight, typical, params, &sf)?;
            push(found, &groups, true, &mut out)?;
        }
    }
    let secs = if sp.fragments.is_some() {
        t.elapsed().as_secs_f64()
    } else {
        0.0
    };
    Ok((out, secs))
}

/// The small-apple step's spheres on `clusters`: [`locate_fruits_with_sight`] with the step's
/// settings `lp`, the front-facing proposals ([`RecallParams::front_facing`]) and the
/// fixed-radius proposals of the clusters no sphere came from ([`SmallParams::fixed_radius`]).
#[allow(clippy::too_many_arguments)]
fn small_fits(
    cloud: &PointCloud,
    clusters: &[Vec<usize>],
    viewpoint: [f64; 3],
    lp: &LocateParams,
    sight: Option<&SightIndex>,
    typical: f64,
    params: &RecallParams,
    sp: &SmallParams,
) -> Result<Vec<LocatedFruit>> {
    let mut found = locate_fruits_with_sight(&cloud.positions, clusters, viewpoint, lp, sight)?;
    if let Some(share) = params.front_facing {
        found = front_facing(
            &cloud.positions,
            clusters,
            found,
            viewpoint,
            lp,
            sight,
            Some(typical),
            share,
        )?;
    }
    if sp.fixed_radius {
        found.extend(fixed_radius_fruits(
            &cloud.positions,
            clusters,
            &found,
            viewpoint,
            lp,
            sight,
            typical,
            sp,
        )?);
    }
    Ok(found)
}

/// The small-apple step's fixed-radius proposals ([`super::fruit_fixed`]): for every cluster of
/// `clusters` that no fruit of `found` came from, a sphere of radius `typical` fitted to it,
/// kept when it holds `sp.min_inliers` within `sp.threshold` and passes `lp`'s line-of-sight
/// test (with `sight` when it was built for these points), then refined with `lp`.
#[allow(clippy::too_many_arguments)]
fn fixed_radius_fruits(
    points: &[[f64; 3]],
    clusters: &[Vec<usize>],
    found: &[LocatedFruit],
    viewpoint: [f64; 3],
    lp: &LocateParams,
    sight: Option<&SightIndex>,
    typical: f64,
    sp: &SmallParams,
) -> Result<Vec<LocatedFruit>> {
    let mut used = vec![false; clusters.len()];
    for f in found {
        for &k in &f.clusters {
            if let Some(u) = used.get_mut(k) {
                *u = true;
            }
        }
    }
    let mut own = None;
    let sight = lp
        .see_through
        .as_ref()
        .map(|st| SightIndex::reuse_or_build(sight, &mut own, points, viewpoint, st.cell));
    let mut cands = Vec::new();
    for (k, cl) in clusters.iter().enumerate() {
        if used[k] {
            continue;
        }
        let Some(s) = super::fruit_fixed::fit_fixed_radius(points, cl, viewpoint, typical, 30)
        else {
            continue;
        };
        let inliers: Vec<usize> = cl
            .iter()
            .copied()
            .filter(|&i| s.residual(&points[i]) < sp.threshold)
            .collect();
        if inliers.len() < sp.min_inliers {
            continue;
        }
        if let (Some(st), Some(x)) = (&lp.see_through, sight)
            && !x.accepts(&s, inliers.len(), st)
        {
            continue;
        }
        let mut pool = cl.clone();
        pool.sort_unstable();
        cands.push(crate::fruit::FruitCandidate {
            sphere: s,
            inliers,
            pool,
            clusters: vec![k],
        });
    }
    if cands.is_empty() {
        return Ok(Vec::new());
    }
    crate::fruit::refine_candidates(points, &cands, viewpoint, lp)
}

/// Share of `inliers` on the half of `sphere` facing `viewpoint` (1 for an empty set): about 1
/// for a fruit's visible cap, about 0 for a sphere fitted to the far side of a cap.
pub(super) fn facing_share(
    points: &[[f64; 3]],
    inliers: &[usize],
    sphere: &Sphere,
    viewpoint: [f64; 3],
) -> f64 {
    if inliers.is_empty() {
        return 1.0;
    }
    let c = sphere.center;
    let v = [
        viewpoint[0] - c[0],
        viewpoint[1] - c[1],
        viewpoint[2] - c[2],
    ];
    let front = inliers
        .iter()
        .filter(|&&i| {
            let p = points[i];
            (p[0] - c[0]) * v[0] + (p[1] - c[1]) * v[1] + (p[2] - c[2]) * v[2] > 0.0
        })
        .count();
    front as f64 / inliers.len() as f64
}

/// Front-facing proposals ([`RecallParams::front_facing`], module docs step 9): every fruit of
/// `found` with less than `min_share` of its inliers on its sensor-facing half is fitted again
/// with the radius fixed (`typical`, else its own) from a start behind its inliers
/// ([`super::fruit_fixed::fit_fixed_radius`]); the new sphere replaces it, refined like every
/// candidate, when it keeps `lp`'s inlier minimum within `lp`'s threshold among the points of
/// its clusters, passes `lp`'s line-of-sight test and faces the sensor itself. Otherwise the
/// fruit stays as it was (to be judged as before).
#[allow(clippy::too_many_arguments)]
fn front_facing(
    points: &[[f64; 3]],
    clusters: &[Vec<usize>],
    found: Vec<LocatedFruit>,
    viewpoint: [f64; 3],
    lp: &LocateParams,
    sight: Option<&SightIndex>,
    typical: Option<f64>,
    min_share: f64,
) -> Result<Vec<LocatedFruit>> {
    if found
        .iter()
        .all(|f| facing_share(points, &f.inliers, &f.sphere, viewpoint) >= min_share)
    {
        return Ok(found);
    }
    let mut own = None;
    let sight = lp
        .see_through
        .as_ref()
        .map(|st| SightIndex::reuse_or_build(sight, &mut own, points, viewpoint, st.cell));
    let tau = lp.spheres.ransac.threshold;
    let mut out = Vec::with_capacity(found.len());
    for f in found {
        if facing_share(points, &f.inliers, &f.sphere, viewpoint) >= min_share {
            out.push(f);
            continue;
        }
        let r = typical.unwrap_or(f.sphere.radius);
        let Some(s) = super::fruit_fixed::fit_fixed_radius(points, &f.inliers, viewpoint, r, 30)
        else {
            out.push(f);
            continue;
        };
        let mut pool: Vec<usize> = f
            .clusters
            .iter()
            .filter_map(|&k| clusters.get(k))
            .flatten()
            .copied()
            .collect();
        pool.sort_unstable();
        pool.dedup();
        let inliers: Vec<usize> = pool
            .iter()
            .copied()
            .filter(|&i| s.residual(&points[i]) < tau)
            .collect();
        let seen_ok = match (&lp.see_through, sight) {
            (Some(st), Some(x)) => x.accepts(&s, inliers.len(), st),
            _ => true,
        };
        if inliers.len() < lp.spheres.min_inliers || !seen_ok {
            out.push(f);
            continue;
        }
        let cand = crate::fruit::FruitCandidate {
            sphere: s,
            inliers,
            pool,
            clusters: f.clusters.clone(),
        };
        match crate::fruit::refine_candidates(points, &[cand], viewpoint, lp)?
            .into_iter()
            .next()
        {
            Some(g) if facing_share(points, &g.inliers, &g.sphere, viewpoint) >= min_share => {
                out.push(g)
            }
            _ => out.push(f),
        }
    }
    Ok(out)
}

/// The two-sphere test of [`RecallParams::two_sphere`] on the first-pass fruits `first` (not
/// those in `dropped`) larger than `typical` by more than two standard deviations of the
/// split's prior: per fruit split, its index and the two refined fruits. The test is on the
/// fruit's own inliers (do they look like two spheres?); each sphere must pass the
/// line-of-sight test, and neither may duplicate another first-pass fruit (a neighbour found
/// already: the split would find nothing new).
#[allow(clippy::too_many_arguments)]
fn split_first_pass(
    cloud: &PointCloud,
    first: &[LocatedFruit],
    dropped: &[usize],
    viewpoint: [f64; 3],
    locate: &LocateParams,
    sight: Option<&SightIndex>,
    typical: f64,
) -> Result<Vec<(usize, Vec<LocatedFruit>)>> {
    let points = &cloud.positions;
    let merge = locate.spheres.merge_factor;
    let n_min = locate.spheres.min_inliers;
    let sd = SPLIT_PRIOR_SD * typical;
    let params = crate::fruit::multi::TwoSphereParams {
        ransac: crate::fruit::RansacParams {
            radius_min: typical * 0.85,
            radius_max: typical * 1.15,
            ..locate.spheres.ransac
        },
        radius: (typical, sd),
        min_inliers: n_min,
        merge_factor: merge,
    };
    let mut own = None;
    let sight = locate
        .see_through
        .as_ref()
        .map(|st| SightIndex::reuse_or_build(sight, &mut own, points, viewpoint, st.cell));
    let mut out = Vec::new();
    for (k, f) in first.iter().enumerate() {
        if dropped.contains(&k) {
            continue;
        }
        let s = f.sphere;
        if s.radius <= typical + 2.0 * sd {
            continue;
        }
        // The fruit's own support: do its points look like two spheres?
        let pool = &f.inliers;
        let Some(split) = crate::fruit::multi::split_two(points, pool, &s, &params)? else {
            continue;
        };
        let dup = split.spheres.iter().any(|g| {
            first.iter().enumerate().any(|(j, o)| {
                j != k
                    && Sphere::center_distance(&o.sphere, &g.sphere)
                        < merge * (o.sphere.radius + g.sphere.radius)
            })
        });
        let seen_ok = split
            .spheres
            .iter()
            .all(|g| match (&locate.see_through, sight) {
                (Some(st), Some(x)) => x.accepts(&g.sphere, g.inliers.len(), st),
                _ => true,
            });
        if dup || !seen_ok {
            continue;
        }
        let cands: Vec<crate::fruit::FruitCandidate> = split
            .spheres
            .iter()
            .map(|g| crate::fruit::FruitCandidate {
                sphere: g.sphere,
                inliers: g.inliers.clone(),
                pool: pool.clone(),
                clusters: f.clusters.clone(),
            })
            .collect();
        let two = crate::fruit::refine_candidates(points, &cands, viewpoint, locate)?;
        if two.len() == 2
            && Sphere::center_distance(&two[0].sphere, &two[1].sphere)
                >= merge * (two[0].sphere.radius + two[1].sphere.radius)
        {
            out.push((k, two));
        }
    }
    Ok(out)
}

/// The scan-wide settings every candidate is judged with ([`judged`]).
struct Judge {
    /// [`RecallParams::shape`].
    shape: Option<ShapeParams>,
    /// The median chroma of the classifier's apple points, when it labelled any.
    apple_chroma: Option<f64>,
    /// [`RecallParams::chroma`].
    chroma: Option<ChromaParams>,
    /// [`RecallParams::verifier`].
    verifier: Option<&'static Verifier>,
    /// The scan-wide quantities of the verifier's features.
    ctx: ScanContext,
}

/// The candidate `c` (judged by the rules) with its verifier features, and, with a verifier,
/// accepted by its score instead of the rules. `others` are the fruits a candidate's
/// nearest-fruit feature is measured against (the first pass's kept fruits).
fn verified(
    mut c: RecallCandidate,
    arrays: &ScanArrays<'_>,
    judge: &Judge,
    others: &[&LocatedFruit],
    buf: &mut crate::search::NeighborBuf,
) -> Result<RecallCandidate> {
    let view = CandidateView {
        fruit: &c.fruit,
        evidence: &c.evidence,
        shell_needed: c.shell_needed,
        small: c.small,
    };
    let x = candidate_features(arrays, &view, &judge.ctx, others, buf);
    if let Some(v) = judge.verifier {
        let score = v.score(&x)?;
        c.score = Some(score);
        c.accepted = v.accepts(score);
    }
    c.features = x.to_vec();
    Ok(c)
}

/// A candidate judged on its evidence, the same way in the main pass and the small-apple step:
/// its cluster share is its inliers over `pool` (the points of its clusters); it is accepted
/// when its chroma is not far below the scan's
/// apples' ([`ChromaParams::min`]), its shell colour reaches `min_shell` (as the shape rules
/// adjust it, for the step named by `small`, or the apple-red minimum when its inliers are
/// about as red as the scan's apples, whichever is lower) and its cluster share reaches
/// `min_share`.
fn judged(
    fruit: LocatedFruit,
    mut evidence: CandidateEvidence,
    pool: usize,
    judge: &Judge,
    (min_shell, min_share): (f64, f64),
    small: bool,
) -> RecallCandidate {
    evidence.cluster_share = fruit.inliers.len() as f64 / pool.max(1) as f64;
    let mut need = judge.shape.map_or(min_shell, |sh| {
        sh.shell_colour_needed(&evidence, min_shell, small)
    });
    let mut colour_ok = true;
    if let (Some(m), Some(cp)) = (judge.apple_chroma, &judge.chroma) {
        let rel = evidence.chroma / m;
        let settled_flat = match (&judge.shape, cp.flat_se) {
            (Some(sh), Some(se)) => sh.settled_flat(&evidence, se),
            _ => false,
        };
        if rel >= cp.red && !settled_flat {
            need = need.min(if small {
                cp.red_small_shell_colour
            } else {
                cp.red_shell_colour
            });
        }
        colour_ok = rel >= cp.min;
    }
    let accepted =
        colour_ok && evidence.shell_colour >= need && evidence.cluster_share >= min_share;
    RecallCandidate {
        fruit,
        evidence,
        accepted,
        small,
        fragment: false,
        shell_needed: need,
        share_needed: min_share,
        colour_ok,
        rules_accepted: accepted,
        features: Vec::new(),
        score: None,
    }
}

/// What [`evidence_of`] reads besides the fruit, gathered once per recall pass so that every
/// step judges its candidates on the same scan, prediction and colours.
struct EvidenceInputs<'a> {
    cloud: &'a PointCloud,
    index: &'a NeighborIndex,
    viewpoint: [f64; 3],
    pred: &'a ScenePrediction,
    rg: &'a [f64],
    fruit_colour: &'a [bool],
    params: &'a RecallParams,
}

impl EvidenceInputs<'_> {
    /// [`evidence_of`] `fruit`.
    fn of(&self, fruit: &LocatedFruit) -> CandidateEvidence {
        evidence_of(
            self.cloud,
            self.index,
            fruit,
            self.viewpoint,
            self.pred,
            self.rg,
            self.fruit_colour,
            self.params,
        )
    }
}

#[allow(clippy::too_many_arguments)]
fn evidence_of(
    cloud: &PointCloud,
    index: &NeighborIndex,
    fruit: &LocatedFruit,
    viewpoint: [f64; 3],
    pred: &ScenePrediction,
    rg: &[f64],
    fruit_colour: &[bool],
    params: &RecallParams,
) -> CandidateEvidence {
    let s = fruit.sphere;
    let mut class_share = [0.0; 4];
    let mut sum_rg = 0.0;
    for &i in &fruit.inliers {
        if let Some(c) = Class::from_id(pred.labels[i]) {
            class_share[c.id() as usize] += 1.0;
        }
        sum_rg += rg[i];
    }
    let ni = fruit.inliers.len().max(1) as f64;
    for v in &mut class_share {
        *v /= ni;
    }
    let (indices, _) = index.search(&s.center, Search::Radius(s.radius + params.shell));
    let to_view = [
        viewpoint[0] - s.center[0],
        viewpoint[1] - s.center[1],
        viewpoint[2] - s.center[2],
    ];
    let (mut shell, mut red) = (0usize, 0usize);
    for j in indices {
        let p = cloud.positions[j];
        let d = [p[0] - s.center[0], p[1] - s.center[1], p[2] - s.center[2]];
        let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let facing = d[0] * to_view[0] + d[1] * to_view[1] + d[2] * to_view[2] > 0.0;
        if facing && (dist - s.radius).abs() < params.shell {
            shell += 1;
            if fruit_colour[j] {
                red += 1;
            }
        }
    }
    CandidateEvidence {
        inliers: fruit.inliers.len(),
        class_share,
        shell_points: shell,
        shell_colour: red as f64 / shell.max(1) as f64,
        mean_rg: sum_rg / ni,
        chroma: mean_chroma(cloud, &fruit.inliers),
        roundness: roundness(&cloud.positions, &fruit.inliers, &s, viewpoint),
        cluster_share: 0.0,
        shape: shape_evidence(&cloud.positions, &fruit.inliers, &s, viewpoint),
    }
}

/// The mean of [`chroma_of`] over `idx` (0 without colours or points).
fn mean_chroma(cloud: &PointCloud, idx: &[usize]) -> f64 {
    let Some(cols) = &cloud.colors else {
        return 0.0;
    };
    let sum: f64 = idx.iter().filter_map(|&i| cols.get(i)).map(chroma_of).sum();
    sum / idx.len().max(1) as f64
}

/// (R − G)/(R + G + B) of one colour, 0 for black.
pub(crate) fn chroma_of(c: &[f64; 3]) -> f64 {
    let s = c[0] + c[1] + c[2];
    if s > 0.0 { (c[0] - c[1]) / s } else { 0.0 }
}

/// See [`CandidateEvidence::roundness`]. 0 for fewer than 3 points or a degenerate ray.
fn roundness(points: &[[f64; 3]], idx: &[usize], s: &Sphere, viewpoint: [f64; 3]) -> f64 {
    let ray = nalgebra::Vector3::new(
        s.center[0] - viewpoint[0],
        s.center[1] - viewpoint[1],
        s.center[2] - viewpoint[2],
    );
    let Some(w) = ray.try_normalize(1e-12) else {
        return 0.0;
    };
    if idx.len() < 3 {
        return 0.0;
    }
    // An orthonormal basis (u, v) of the plane perpendicular to the ray.
    let helper = if w.x.abs() < 0.9 {
        nalgebra::Vector3::x()
    } else {
        nalgebra::Vector3::y()
    };
    let u = w.cross(&helper).normalize();
    let v = w.cross(&u);
    let n = idx.len() as f64;
    let (mut su, mut sv, mut suu, mut svv, mut suv) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &i in idx {
        let p = nalgebra::Vector3::from(points[i]);
        let (a, b) = (p.dot(&u), p.dot(&v));
        su += a;
        sv += b;
        suu += a * a;
        svv += b * b;
        suv += a * b;
    }
    let (mu, mv) = (su / n, sv / n);
    let (cuu, cvv, cuv) = (suu / n - mu * mu, svv / n - mv * mv, suv / n - mu * mv);
    let tr = cuu + cvv;
    let disc = ((cuu - cvv).powi(2) + 4.0 * cuv * cuv).sqrt();
    let (l1, l2) = (0.5 * (tr + disc), (0.5 * (tr - disc)).max(0.0));
    if l1 <= 0.0 {
        return 0.0;
    }
    (l2 / l1).sqrt()
}

#[cfg(test)]
pub(super) mod tests {
    use super::super::fruit_verifier::FEATURE_NAMES;
    use super::*;
    use crate::fruit::LocateParams;

    /// The default settings with the rules deciding (no verifier): what most tests here check.
    fn rules() -> RecallParams {
        RecallParams {
            verifier: None,
            ..RecallParams::default()
        }
    }

    /// The sensor-facing cap (polar angle < 70° from the ray to the origin) of a sphere, on a
    /// regular grid of about 2 mm (also used by the tests of [`super::super::fruit_size`]).
    pub(in crate::pipeline) fn cap(center: [f64; 3], r: f64) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        let steps = 40;
        for i in 0..steps {
            let theta = 70f64.to_radians() * (i as f64 + 0.5) / steps as f64;
            let ring = ((std::f64::consts::TAU * r * theta.sin()) / 0.002)
                .ceil()
                .max(1.0) as usize;
            for j in 0..ring {
                let phi = std::f64::consts::TAU * j as f64 / ring as f64;
                // The cap faces −z (the sensor at the origin looks along +z).
                out.push([
                    center[0] + r * theta.sin() * phi.cos(),
                    center[1] + r * theta.sin() * phi.sin(),
                    center[2] - r * theta.cos(),
                ]);
            }
        }
        out
    }

    /// A sphere fitted to the far side of a cap (its inliers on the half away from the sensor) is
    /// proposed again facing the sensor, on the apple; without the step it stays where it was.
    #[test]
    fn a_sphere_bulging_away_is_proposed_again_facing_the_sensor() {
        let (c, r) = ([0.03, -0.02, 1.4], 0.042);
        // A sliver: the part of the cap within 35° of the ray, seen through leaves.
        let pts: Vec<[f64; 3]> = cap(c, r)
            .into_iter()
            .filter(|p| (c[2] - p[2]) / r > 35f64.to_radians().cos())
            .collect();
        let idx: Vec<usize> = (0..pts.len()).collect();
        let d = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        let ray = [c[0] / d, c[1] / d, c[2] / d];
        // The mirror sphere: the same cap on its far side, centre 2r nearer the sensor.
        let flipped = Sphere {
            center: [
                c[0] - 2.0 * r * ray[0],
                c[1] - 2.0 * r * ray[1],
                c[2] - 2.0 * r * ray[2],
            ],
            radius: r,
        };
        assert!(facing_share(&pts, &idx, &flipped, [0.0; 3]) < 0.1);
        let fruit = LocatedFruit {
            sphere: flipped,
            inliers: idx.clone(),
            rms: 0.0,
            visible_fraction: 0.3,
            blocked: true,
            clusters: vec![0],
        };
        let truth = Sphere {
            center: c,
            radius: r,
        };
        let lp = LocateParams::default();
        let clusters = vec![idx.clone()];
        let out = front_facing(
            &pts,
            &clusters,
            vec![fruit.clone()],
            [0.0; 3],
            &lp,
            None,
            Some(r),
            0.5,
        )
        .unwrap();
        assert_eq!(out.len(), 1);
        assert!(
            out[0].sphere.center_distance(&truth) < 0.003,
            "{:?}",
            out[0].sphere
        );
        assert!(facing_share(&pts, &out[0].inliers, &out[0].sphere, [0.0; 3]) > 0.9);
        // A sphere that faces the sensor already is left as it is.
        let good = LocatedFruit {
            sphere: truth,
            ..fruit
        };
        let kept = front_facing(
            &pts,
            &clusters,
            vec![good.clone()],
            [0.0; 3],
            &lp,
            None,
            Some(r),
            0.5,
        )
        .unwrap();
        assert_eq!(kept, vec![good]);
    }

    /// A scene: apple A (red, labelled leaf by the "classifier"), apple B (red, labelled apple,
    /// given as a first-pass fruit), a green leaf patch (labelled leaf), all in front of the
    /// sensor at the origin.
    fn scene() -> (PointCloud, ScenePrediction, Vec<LocatedFruit>) {
        let a = cap([0.0, 0.0, 1.0], 0.04);
        let b = cap([0.3, 0.0, 1.0], 0.04);
        let mut pos = Vec::new();
        let mut col = Vec::new();
        let mut lab = Vec::new();
        let red = [0.55, 0.12, 0.08];
        let green = [0.12, 0.45, 0.10];
        for p in &a {
            pos.push(*p);
            col.push(red);
            lab.push(Class::Leaf.id());
        }
        let b_rows: Vec<usize> = (pos.len()..pos.len() + b.len()).collect();
        for p in &b {
            pos.push(*p);
            col.push(red);
            lab.push(Class::Apple.id());
        }
        for i in 0..60 {
            for j in 0..60 {
                pos.push([-0.35 + 0.003 * i as f64, -0.09 + 0.003 * j as f64, 1.0]);
                col.push(green);
                lab.push(Class::Leaf.id());
            }
        }
        let n = pos.len();
        let mut cloud = PointCloud::from_positions(pos);
        cloud.colors = Some(col);
        let pred = ScenePrediction {
            units: super::super::Units::Metres,
            classes: Class::TREE.to_vec(),
            labels: lab,
            point_segments: vec![-1; n],
            processed_points: n,
            segments: Vec::new(),
            timings: Vec::new(),
            warnings: Vec::new(),
        };
        let first = vec![LocatedFruit {
            sphere: Sphere {
                center: [0.3, 0.0, 1.0],
                radius: 0.04,
            },
            inliers: b_rows,
            rms: 0.0,
            visible_fraction: 1.0,
            blocked: false,
            clusters: vec![0],
        }];
        (cloud, pred, first)
    }

    #[test]
    fn recalls_the_red_cap_the_classifier_called_leaf() {
        let (cloud, pred, first) = scene();
        let r = recall_fruits(
            &cloud,
            &NeighborIndex::from_cloud(&cloud).unwrap(),
            &pred,
            &first,
            [0.0; 3],
            &LocateParams::default(),
            None,
            None,
            None,
            &rules(),
        )
        .unwrap();
        assert!(
            r.learned,
            "both classes are labelled, so the threshold is learned"
        );
        // Medians of R − G in u8: apple 140 − 31 = 109 (B), leaf 31 − 115 = −84: midpoint 12.5.
        assert!(
            (r.threshold - 12.5).abs() < 1e-9,
            "threshold {}",
            r.threshold
        );
        let kept: Vec<&LocatedFruit> = r.accepted().collect();
        assert_eq!(kept.len(), 1, "candidates {:?}", r.candidates);
        let s = kept[0].sphere;
        assert!(
            s.center_distance(&Sphere {
                center: [0.0, 0.0, 1.0],
                radius: 0.04
            }) < 0.002
        );
        assert!((s.radius - 0.04).abs() < 0.002, "radius {}", s.radius);
        // B is explained by the first pass: none of its points is a candidate.
        assert!(
            r.candidate_points
                .iter()
                .all(|i| !first[0].inliers.contains(i))
        );
        let e = &r.candidates[0].evidence;
        assert!(e.shell_colour > 0.9 && e.cluster_share > 0.9, "{e:?}");
        assert_eq!(e.class_share[Class::Leaf.id() as usize], 1.0);
    }

    /// Two touching red apples the first pass fitted as one large sphere (all their points its
    /// inliers) are split into two fruits on the apples when the scan's typical radius is known
    /// (step 11); without the step the sphere stays.
    #[test]
    fn one_sphere_over_two_touching_apples_is_split() {
        let r = 0.04;
        let truths = [[-r, 0.0, 1.0], [r, 0.0, 1.0]];
        let mut pos = cap(truths[0], r);
        pos.extend(cap(truths[1], r));
        let n = pos.len();
        let mut cloud = PointCloud::from_positions(pos);
        cloud.colors = Some(vec![[0.55, 0.12, 0.08]; n]);
        let pred = ScenePrediction {
            units: super::super::Units::Metres,
            classes: Class::TREE.to_vec(),
            labels: vec![Class::Apple.id(); n],
            point_segments: vec![-1; n],
            processed_points: n,
            segments: Vec::new(),
            timings: Vec::new(),
            warnings: Vec::new(),
        };
        let all: Vec<usize> = (0..n).collect();
        let start = Sphere {
            center: [0.0, 0.0, 1.03],
            radius: 0.06,
        };
        let span = crate::fruit::fit_geometric(&cloud.positions, &all, &start, &Default::default())
            .unwrap()
            .sphere;
        assert!(span.radius > 1.1 * r, "{span:?}");
        let first = vec![LocatedFruit {
            sphere: span,
            inliers: all,
            rms: 0.0,
            visible_fraction: 1.0,
            blocked: false,
            clusters: vec![0],
        }];
        let index = NeighborIndex::from_cloud(&cloud).unwrap();
        let run = |two_sphere: bool| {
            recall_fruits(
                &cloud,
                &index,
                &pred,
                &first,
                [0.0; 3],
                &LocateParams::default(),
                None,
                None,
                Some(r),
                &RecallParams {
                    two_sphere,
                    ..rules()
                },
            )
            .unwrap()
        };
        let on = run(true);
        assert_eq!(on.dropped_first, vec![0]);
        let kept: Vec<&LocatedFruit> = on.accepted().collect();
        assert_eq!(kept.len(), 2, "{:?}", on.candidates);
        for t in truths {
            let truth = Sphere {
                center: t,
                radius: r,
            };
            assert!(
                kept.iter()
                    .any(|f| f.sphere.center_distance(&truth) < 0.003),
                "no fruit on {t:?}: {kept:?}"
            );
        }
        let off = run(false);
        assert!(off.dropped_first.is_empty());
    }

    /// A small patch (4 × 4 points on a 2.3 mm grid) of a red apple of radius 40 mm, labelled
    /// leaf: too few points for a cluster of the main step (20), found by the small-apple step
    /// when the scan's typical radius is known.
    #[test]
    fn the_small_step_finds_a_patch_of_a_hidden_apple() {
        let (mut cloud, pred, first) = scene();
        let c = [-0.2, 0.2, 1.0];
        let r = 0.04;
        let mut patch = Vec::new();
        for i in 0..4 {
            for j in 0..4 {
                let (x, y) = (0.0023 * (i as f64 - 1.5), 0.0023 * (j as f64 - 1.5));
                patch.push([c[0] + x, c[1] + y, c[2] - (r * r - x * x - y * y).sqrt()]);
            }
        }
        let mut pred = pred;
        for p in &patch {
            cloud.positions.push(*p);
            cloud.colors.as_mut().unwrap().push([0.55, 0.12, 0.08]);
            pred.labels.push(Class::Leaf.id());
            pred.point_segments.push(-1);
        }
        let index = NeighborIndex::from_cloud(&cloud).unwrap();
        let run = |typical: Option<f64>| {
            recall_fruits(
                &cloud,
                &index,
                &pred,
                &first,
                [0.0; 3],
                &LocateParams::default(),
                None,
                None,
                typical,
                &rules(),
            )
            .unwrap()
        };
        let truth = Sphere {
            center: c,
            radius: r,
        };
        let near = |res: &RecallResult| {
            res.candidates
                .iter()
                .filter(|k| k.accepted && k.fruit.sphere.center_distance(&truth) < 0.5 * r)
                .count()
        };
        let without = run(None);
        assert_eq!(near(&without), 0, "{:?}", without.candidates);
        assert!(without.candidates.iter().all(|k| !k.small));
        let with = run(Some(0.04));
        assert_eq!(near(&with), 1, "{:?}", with.candidates);
        let k = with.candidates.iter().find(|k| k.small).unwrap();
        assert!(
            k.accepted && k.fruit.sphere.center_distance(&truth) < 0.003,
            "{k:?}"
        );
        // Apple A is still found by the main step, once.
        assert_eq!(with.accepted().count(), 2);
    }

    #[test]
    fn the_fragment_round_joins_two_patches_of_one_hidden_apple() {
        // Apple C seen through leaves as two 9-point patches 24 mm apart (a 19 mm gap): each
        // below the small step's 12 points, together one group of the fragment round.
        let (mut cloud, mut pred, first) = scene();
        let c = [-0.2, 0.2, 1.0];
        let r = 0.04;
        for dx in [-0.012, 0.012] {
            for i in 0..3 {
                for j in 0..3 {
                    let (x, y) = (dx + 0.0023 * (i as f64 - 1.0), 0.0023 * (j as f64 - 1.0));
                    cloud.positions.push([
                        c[0] + x,
                        c[1] + y,
                        c[2] - (r * r - x * x - y * y).sqrt(),
                    ]);
                    cloud.colors.as_mut().unwrap().push([0.55, 0.12, 0.08]);
                    pred.labels.push(Class::Leaf.id());
                    pred.point_segments.push(-1);
                }
            }
        }
        let index = NeighborIndex::from_cloud(&cloud).unwrap();
        let truth = Sphere {
            center: c,
            radius: r,
        };
        let run = |fragments: Option<FragmentParams>| {
            let mut params = rules();
            if let Some(sp) = params.small.as_mut() {
                sp.fragments = fragments;
            }
            recall_fruits(
                &cloud,
                &index,
                &pred,
                &first,
                [0.0; 3],
                &LocateParams::default(),
                None,
                None,
                Some(0.04),
                &params,
            )
            .unwrap()
        };
        let near = |res: &RecallResult| -> Vec<RecallCandidate> {
            res.candidates
                .iter()
                .filter(|k| k.accepted && k.fruit.sphere.center_distance(&truth) < 0.5 * r)
                .cloned()
                .collect()
        };
        let without = run(None);
        assert!(near(&without).is_empty(), "{:?}", without.candidates);
        assert!(without.candidates.iter().all(|k| !k.fragment));
        assert_eq!(without.fragment_seconds, 0.0);
        let with = run(Some(FragmentParams {
            join: 0.025,
            min_inliers: 12,
        }));
        let found = near(&with);
        assert_eq!(found.len(), 1, "{:?}", with.candidates);
        assert!(found[0].small && found[0].fragment, "{:?}", found[0]);
        assert_eq!(found[0].fruit.inliers.len(), 18);
        assert!(found[0].fruit.sphere.center_distance(&truth) < 0.005);
        // Joined at 15 mm the patches stay apart: nothing more than without the round.
        let apart = run(Some(FragmentParams {
            join: 0.015,
            min_inliers: 12,
        }));
        assert!(near(&apart).is_empty(), "{:?}", apart.candidates);
    }

    /// The scene with apple A's points beyond `deg` from the ray turned green (a leaf hugs
    /// it): the red cap left is (1 − cos deg)/(1 − cos 70°) of its visible shell.
    fn hugged_scene(deg: f64) -> (PointCloud, ScenePrediction, Vec<LocatedFruit>) {
        let (mut cloud, pred, first) = scene();
        let green = [0.12, 0.45, 0.10];
        let a = [0.0, 0.0, 1.0];
        let colors = cloud.colors.as_mut().unwrap();
        for (p, c) in cloud.positions.iter().zip(colors.iter_mut()) {
            let d = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if (dist - 0.04).abs() < 1e-9 && -d[2] / dist < deg.to_radians().cos() {
                *c = green;
            }
        }
        (cloud, pred, first)
    }

    fn run_recall(
        (cloud, pred, first): &(PointCloud, ScenePrediction, Vec<LocatedFruit>),
        params: &RecallParams,
    ) -> RecallResult {
        recall_fruits(
            cloud,
            &NeighborIndex::from_cloud(cloud).unwrap(),
            pred,
            first,
            [0.0; 3],
            &LocateParams::default(),
            None,
            None,
            None,
            params,
        )
        .unwrap()
    }

    /// A verifier whose stages score every row `p` (a one-leaf forest of class frequencies
    /// [1 − p, p]) with the given thresholds, leaked to `'static` as the settings hold it.
    fn constant_verifier(p: f64, recall: f64, first: Option<f64>) -> &'static Verifier {
        use super::super::fruit_verifier::{N_FEATURES, VerifierStage, VerifierTraining};
        use crate::classify::{ForestParams, RandomForest, ScaleMethod, Scaler, forest::Node};
        let stage = |threshold: f64| VerifierStage {
            scaler: Scaler::fit(
                &[vec![0.0; N_FEATURES], vec![1.0; N_FEATURES]],
                ScaleMethod::ZScore,
            )
            .unwrap(),
            forest: RandomForest {
                classes: vec![0, 1],
                n_features: N_FEATURES,
                trees: vec![vec![Node::Leaf(vec![1.0 - p, p])]],
            },
            threshold,
        };
        let training = VerifierTraining {
            train_seeds: Vec::new(),
            validation_seeds: Vec::new(),
            train_samples: 0,
            train_positives: 0,
            validation_samples: 0,
            validation_positives: 0,
            rules_accepted: [0, 0],
            verifier_accepted: [0, 0],
            first_pass_dropped: [0, 0],
            criterion: String::new(),
            forest: ForestParams::default(),
        };
        Box::leak(Box::new(Verifier::new(
            stage(recall),
            first.map(stage),
            training,
        )))
    }

    /// With a verifier the score decides: the red cap the rules accept is rejected by a
    /// verifier that scores it below its threshold (and reported as such), and the first-pass
    /// fruit is dropped by a first-pass stage that scores it below its own.
    #[test]
    fn the_verifier_decides_instead_of_the_rules() {
        let (cloud, pred, first) = scene();
        let index = NeighborIndex::from_cloud(&cloud).unwrap();
        let run = |verifier: Option<&'static Verifier>| {
            recall_fruits(
                &cloud,
                &index,
                &pred,
                &first,
                [0.0; 3],
                &LocateParams::default(),
                None,
                None,
                None,
                &RecallParams {
                    verifier,
                    ..rules()
                },
            )
            .unwrap()
        };
        let rules = run(None);
        assert_eq!(rules.accepted().count(), 1);
        assert!(rules.candidates.iter().all(|c| c.score.is_none()));
        assert_eq!(rules.candidates[0].features.len(), FEATURE_NAMES.len());
        assert_eq!(rules.first_features.len(), 1);
        // Score 0.3 against a recall threshold of 0.5: rejected; the first-pass stage (none).
        let low = run(Some(constant_verifier(0.3, 0.5, None)));
        assert_eq!(low.accepted().count(), 0);
        let c = &low.candidates[0];
        assert!(
            c.rules_accepted && c.rejected_by() == Some("verifier"),
            "{c:?}"
        );
        assert_eq!(c.score, Some(0.3));
        assert!(low.dropped_first.is_empty());
        // Threshold 0.2: accepted; a first-pass threshold of 0.4 drops the first fruit.
        let high = run(Some(constant_verifier(0.3, 0.2, Some(0.4))));
        assert_eq!(high.dropped_first, vec![0]);
        assert_eq!(high.dropped[0].rejected_by(), Some("verifier"));
        // ... and its points are offered again: its apple is a candidate now, accepted too.
        assert!(high.candidate_points.contains(&first[0].inliers[0]));
        assert_eq!(high.accepted().count(), 2);
        assert!(
            high.accepted()
                .any(|f| f.sphere.center_distance(&first[0].sphere) < 0.002)
        );
    }

    #[test]
    fn a_green_shell_rejects_the_candidate() {
        // 45°: a red share of 0.45 (without the shape and chroma rules, which lower the bar
        // for a round or apple-red candidate).
        let s = hugged_scene(45.0);
        let run = |min_shell_colour: f64| {
            run_recall(
                &s,
                &RecallParams {
                    min_shell_colour,
                    shape: None,
                    chroma: None,
                    ..rules()
                },
            )
        };
        let strict = run(rules().min_shell_colour);
        assert_eq!(strict.candidates.len(), 1, "{:?}", strict.candidates);
        let e = strict.candidates[0].evidence;
        assert!((0.35..0.55).contains(&e.shell_colour), "{e:?}");
        assert!(!strict.candidates[0].accepted);
        assert_eq!(strict.accepted().count(), 0);
        let loose = run(0.3);
        assert_eq!(loose.accepted().count(), 1);
    }

    /// A round candidate half of the fruit colour (a leaf hugs it beyond 50°: red share
    /// (1 − cos 50°)/(1 − cos 70°) = 0.54) is kept by the shape rules and not without them
    /// (the chroma rules, which would keep it too, left out).
    #[test]
    fn a_round_candidate_needs_less_fruit_colour() {
        let s = hugged_scene(50.0);
        let no_chroma = RecallParams {
            chroma: None,
            ..rules()
        };
        let without = run_recall(
            &s,
            &RecallParams {
                shape: None,
                ..no_chroma
            },
        );
        assert_eq!(without.candidates.len(), 1, "{:?}", without.candidates);
        let e = without.candidates[0].evidence;
        assert!((0.45..0.6).contains(&e.shell_colour), "{e:?}");
        assert_eq!(without.accepted().count(), 0);
        let with = run_recall(&s, &no_chroma);
        assert!(with.candidates[0].evidence.shape.curvature[0] > 0.6);
        assert_eq!(with.accepted().count(), 1, "{:?}", with.candidates);
        assert!(with.dropped_first.is_empty());
    }

    /// The chroma rules: a candidate hugged by a leaf beyond 48° (shell colour about
    /// (1 − cos 48°)/(1 − cos 70°) = 0.5), without the shape rules, is kept when its own points are as red as
    /// the scan's apple points, and rejected whatever its shell when they are brown (R − G still
    /// above the threshold, chroma 0.2 of the apples').
    #[test]
    fn the_chroma_rules_keep_red_and_reject_brown_candidates() {
        let params = RecallParams {
            shape: None,
            ..rules()
        };
        let red = run_recall(&hugged_scene(48.0), &params);
        assert_eq!(red.candidates.len(), 1, "{:?}", red.candidates);
        let e = red.candidates[0].evidence;
        assert!(e.shell_colour < params.min_shell_colour, "{e:?}");
        let m = red.chroma_medians.0.unwrap();
        assert!((e.chroma / m - 1.0).abs() < 1e-9, "{e:?} {m}");
        assert_eq!(red.accepted().count(), 1, "{:?}", red.candidates);
        // Apple A brown: R − G 0.16 (above the threshold), chroma 0.16 / 0.7 = 0.23.
        let (mut cloud, pred, first) = scene();
        let a = [0.0, 0.0, 1.0];
        let colors = cloud.colors.as_mut().unwrap();
        for (p, c) in cloud.positions.iter().zip(colors.iter_mut()) {
            let d = ((p[0] - a[0]).powi(2) + (p[1] - a[1]).powi(2) + (p[2] - a[2]).powi(2)).sqrt();
            if (d - 0.04).abs() < 1e-9 {
                *c = [0.35, 0.19, 0.16];
            }
        }
        let brown = run_recall(&(cloud, pred, first), &params);
        assert_eq!(brown.candidates.len(), 1, "{:?}", brown.candidates);
        let k = &brown.candidates[0];
        assert!(k.evidence.shell_colour > 0.9, "{:?}", k.evidence);
        assert!(!k.accepted && k.rejected_by() == Some("chroma"), "{k:?}");
    }

    /// A first-pass fruit on a leaf the classifier labelled apple (a round green cap, so the
    /// shape rules keep it) is dropped by the leaf-coloured rule ([`ChromaParams::first_split`])
    /// and kept without it; the true first-pass apple B is kept either way.
    #[test]
    fn a_leaf_coloured_first_pass_fruit_is_dropped() {
        let (mut cloud, mut pred, mut first) = scene();
        let c = [0.0, 0.3, 1.0];
        let rows: Vec<usize> = (cloud.len()..cloud.len() + cap(c, 0.03).len()).collect();
        for p in cap(c, 0.03) {
            cloud.positions.push(p);
            cloud.colors.as_mut().unwrap().push([0.12, 0.45, 0.10]);
            pred.labels.push(Class::Apple.id());
            pred.point_segments.push(-1);
        }
        first.push(LocatedFruit {
            sphere: Sphere {
                center: c,
                radius: 0.03,
            },
            inliers: rows,
            rms: 0.0,
            visible_fraction: 0.5,
            blocked: false,
            clusters: vec![1],
        });
        let s = (cloud, pred, first);
        let with = run_recall(&s, &rules());
        assert_eq!(with.dropped_first, vec![1], "{:?}", with.dropped);
        let d = &with.dropped[0];
        assert!(!d.colour_ok && d.rejected_by() == Some("chroma"), "{d:?}");
        // Leaf median −0.49, apple median (B) 0.57: the minimum 0.3 of the way between.
        let (a, l) = (
            with.chroma_medians.0.unwrap(),
            with.chroma_medians.1.unwrap(),
        );
        let m = with.first_chroma_min.unwrap();
        assert!((m - (l + 0.3 * (a - l))).abs() < 1e-12 && d.evidence.chroma < m);
        let off = |cp: ChromaParams| {
            run_recall(
                &s,
                &RecallParams {
                    chroma: Some(cp),
                    ..rules()
                },
            )
        };
        let without = off(ChromaParams {
            first_split: None,
            ..ChromaParams::default()
        });
        assert!(without.dropped_first.is_empty() && without.first_chroma_min.is_none());
        // Medians closer than the separation minimum: the rule stays out.
        let close = off(ChromaParams {
            first_min_separation: 2.0,
            ..ChromaParams::default()
        });
        assert!(close.dropped_first.is_empty() && close.first_chroma_min.is_none());
    }

    /// The apple-red minimum ([`ChromaParams::red_shell_colour`]) is not for a candidate whose
    /// surface is settled flat ([`ChromaParams::flat_se`]): a 150-inlier red branch sphere
    /// (curvatures 0.1 and 1.9 with standard errors 0.08 and 0.15) of shell colour 0.64 is kept
    /// without the rule and rejected with it, while a sliver of the same evidence but an
    /// unsettled curvature (standard error 0.5) is kept either way.
    #[test]
    fn a_settled_flat_candidate_needs_the_flat_shell_colour_however_red() {
        let fruit = LocatedFruit {
            sphere: Sphere {
                center: [0.0, 0.0, 1.5],
                radius: 0.05,
            },
            inliers: (0..150).collect(),
            rms: 0.003,
            visible_fraction: 0.6,
            blocked: false,
            clusters: vec![0],
        };
        let evidence = |se: f64| CandidateEvidence {
            inliers: 150,
            class_share: [0.0, 0.0, 1.0, 0.0],
            shell_points: 160,
            shell_colour: 0.64,
            mean_rg: 40.0,
            chroma: 0.36,
            roundness: 0.6,
            cluster_share: 0.0,
            shape: ShapeEvidence {
                points: 150,
                curvature: [0.1, 1.9],
                curvature_se: [se, 0.15],
            },
        };
        let judge = |flat_se: Option<f64>| Judge {
            shape: Some(ShapeParams::default()),
            apple_chroma: Some(0.3),
            chroma: Some(ChromaParams {
                flat_se,
                ..ChromaParams::default()
            }),
            verifier: None,
            ctx: ScanContext {
                viewpoint: [0.0; 3],
                typical: None,
                threshold: 0.0,
                chroma_medians: (None, None),
                apple_brightness: None,
            },
        };
        let run = |se: f64, flat_se: Option<f64>| {
            judged(
                fruit.clone(),
                evidence(se),
                160,
                &judge(flat_se),
                (0.6, 0.3),
                false,
            )
        };
        let branch = run(0.08, Some(0.3));
        assert!(!branch.accepted && branch.shell_needed == 0.8, "{branch:?}");
        assert_eq!(branch.rejected_by(), Some("shell-colour"));
        let session12 = run(0.08, None);
        assert!(
            session12.accepted && session12.shell_needed == 0.45,
            "{session12:?}"
        );
        assert!(run(0.5, Some(0.3)).accepted);
    }

    /// A first-pass fruit laid against a branch (a grey-green cylinder of the apple's radius,
    /// its band within 5 mm of the sphere labelled apple) is dropped by the shape rules; the true first-pass apple B is not.
    #[test]
    fn a_first_pass_sphere_on_a_branch_is_dropped() {
        let (mut cloud, mut pred, mut first) = scene();
        let (r, axis) = (0.04, [0.0, -0.3, 1.0]);
        let mut band = Vec::new();
        for i in 0..100 {
            for j in 0..40 {
                let x = -0.1 + 0.002 * i as f64;
                let a = (j as f64 / 39.0 - 0.5) * 140f64.to_radians();
                let p = [x, axis[1] + r * a.sin(), axis[2] - r * a.cos()];
                // The inliers of a sphere of radius r centred on the axis: its 5 mm band.
                // The classifier called the band apple and the rest of the branch branch.
                let d = (x * x + r * r).sqrt() - r;
                let label = if d < 0.005 {
                    band.push(cloud.positions.len());
                    Class::Apple
                } else {
                    Class::Branch
                };
                cloud.positions.push(p);
                cloud.colors.as_mut().unwrap().push([0.22, 0.25, 0.15]);
                pred.labels.push(label.id());
                pred.point_segments.push(-1);
            }
        }
        first.push(LocatedFruit {
            sphere: Sphere {
                center: axis,
                radius: r,
            },
            inliers: band,
            rms: 0.002,
            visible_fraction: 0.5,
            blocked: false,
            clusters: vec![1],
        });
        let s = (cloud, pred, first);
        let with = run_recall(&s, &rules());
        assert_eq!(with.dropped_first, vec![1]);
        let without = run_recall(
            &s,
            &RecallParams {
                shape: None,
                ..rules()
            },
        );
        assert!(without.dropped_first.is_empty());
    }

    #[test]
    fn bad_input_and_parameters_are_errors() {
        let (cloud, pred, first) = scene();
        let lp = LocateParams::default();
        let index = NeighborIndex::from_cloud(&cloud).unwrap();
        let mut grey = cloud.clone();
        grey.colors = None;
        assert!(
            recall_fruits(
                &grey,
                &index,
                &pred,
                &first,
                [0.0; 3],
                &lp,
                None,
                None,
                None,
                &rules()
            )
            .is_err()
        );
        let mut short = pred.clone();
        short.labels.pop();
        assert!(
            recall_fruits(
                &cloud,
                &index,
                &short,
                &first,
                [0.0; 3],
                &lp,
                None,
                None,
                None,
                &rules()
            )
            .is_err()
        );
        for bad in [
            RecallParams {
                colour_split: 1.5,
                ..rules()
            },
            RecallParams {
                min_shell_colour: f64::NAN,
                ..rules()
            },
            RecallParams {
                min_cluster_share: -0.1,
                ..rules()
            },
            RecallParams {
                shell: 0.0,
                ..rules()
            },
            RecallParams {
                small: Some(SmallParams {
                    band: 1.0,
                    ..SmallParams::default()
                }),
                ..rules()
            },
            RecallParams {
                small: Some(SmallParams {
                    min_inliers: 4,
                    ..SmallParams::default()
                }),
                ..rules()
            },
            RecallParams {
                shape: Some(ShapeParams {
                    curved_shell_colour: 1.2,
                    ..ShapeParams::default()
                }),
                ..rules()
            },
            RecallParams {
                chroma: Some(ChromaParams {
                    min: 0.9,
                    red: 0.8,
                    ..ChromaParams::default()
                }),
                ..rules()
            },
            RecallParams {
                chroma: Some(ChromaParams {
                    first_split: Some(1.5),
                    ..ChromaParams::default()
                }),
                ..rules()
            },
            RecallParams {
                chroma: Some(ChromaParams {
                    flat_se: Some(f64::NAN),
                    ..ChromaParams::default()
                }),
                ..rules()
            },
            RecallParams {
                chroma: Some(ChromaParams {
                    first_min_separation: -0.1,
                    ..ChromaParams::default()
                }),
                ..rules()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
            assert!(
                recall_fruits(
                    &cloud, &index, &pred, &first, [0.0; 3], &lp, None, None, None, &bad
                )
                .is_err()
            );
        }
    }
}
