//! Calibrated visual hull on real photographs (issue 8 item 1): the 36-photo turntable squirrel
//! of the voxel-carving data set with its 36 3×4 projection matrices (`assets/viff.xml`). The
//! hull must be watertight, of plausible size, and its reprojection must match every mask
//! (IoU oracle: the carve keeps exactly the points inside all silhouettes, so each view's
//! reprojection can only lose pixels the other views carve away).

mod common;

use pomona::reconstruct::input::{list_images, read_images, read_opencv_matrices};
use pomona::reconstruct::metrics::mesh_stats;
use pomona::reconstruct::silhouette::{KeyParams, key_image, rgb_to_hsv};
use pomona::reconstruct::visual_hull::{HullParams, carve, reproject};
use std::time::Instant;

#[test]
fn squirrel_hull_is_watertight_and_reprojects_onto_the_masks() {
    let Some(shared) =
        common::shared_dir("squirrel_hull_is_watertight_and_reprojects_onto_the_masks")
    else {
        return;
    };
    let dir = shared.join("data/real/turntable/squirrel/assets");
    let cams = read_opencv_matrices(&dir.join("viff.xml")).unwrap();
    let paths: Vec<_> = list_images(&dir)
        .unwrap()
        .into_iter()
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("image_"))
        })
        .collect();
    assert_eq!(paths.len(), 36);
    assert_eq!(cams.len(), 36);
    let imgs = read_images(&paths).unwrap();
    let (w, h) = (imgs[0].width, imgs[0].height);
    // Border statistics, for the record.
    let img = &imgs[0];
    let mut acc = [0.0; 3];
    let mut n = 0.0;
    for x in 0..w {
        for y in [0, h - 1] {
            let i = 3 * (y * w + x);
            let (hh, s, v) = rgb_to_hsv(
                f64::from(img.data[i]) / 255.0,
                f64::from(img.data[i + 1]) / 255.0,
                f64::from(img.data[i + 2]) / 255.0,
            );
            acc[0] += hh;
            acc[1] += s;
            acc[2] += v;
            n += 1.0;
        }
    }
    println!(
        "border mean H {:.1} S {:.3} V {:.3}",
        acc[0] / n,
        acc[1] / n,
        acc[2] / n
    );
    let key = KeyParams::default();
    let masks: Vec<_> = imgs
        .iter()
        .map(|i| key_image(&i.data, w, h, &key).unwrap())
        .collect();
    println!(
        "hue {:.1}°, dark V max {:?}, mask fill {:.3}",
        masks[0].hue_deg,
        masks[0].dark_v_max,
        masks[0].mask.count() as f64 / (w * h) as f64
    );
    let masks: Vec<_> = masks.into_iter().map(|s| s.mask).collect();
    if let Ok(d) = std::env::var("POMONA_DUMP") {
        let d = std::path::PathBuf::from(d);
        let px: Vec<u8> = masks[0]
            .data
            .iter()
            .map(|&b| if b { 255 } else { 0 })
            .collect();
        image::save_buffer(
            d.join("squirrel_mask0.png"),
            &px,
            w as u32,
            h as u32,
            image::ExtendedColorType::L8,
        )
        .unwrap();
        image::save_buffer(
            d.join("squirrel_img0.png"),
            &imgs[0].data,
            w as u32,
            h as u32,
            image::ExtendedColorType::Rgb8,
        )
        .unwrap();
    }
    let t = Instant::now();
    let hull = carve(&masks, &cams, &HullParams::default()).unwrap();
    let mesh = hull.mesh();
    let st = mesh_stats(&mesh);
    println!(
        "squirrel hull: {} nodes kept of {:?}, step {:.4}, mesh {} v / {} f, V = {:.1}, A = {:.1}, watertight {}, χ = {}, {:.2} s",
        hull.count(),
        hull.dims,
        hull.step,
        st.vertices,
        st.faces,
        st.volume,
        st.area,
        st.watertight,
        st.euler,
        t.elapsed().as_secs_f64()
    );
    if let Ok(d) = std::env::var("POMONA_DUMP") {
        let d = std::path::PathBuf::from(d);
        pomona::io::write_mesh(&d.join("squirrel_hull.ply"), &mesh).unwrap();
        let p = pomona::reconstruct::render::RenderParams::default();
        let px = pomona::reconstruct::render::render_mesh(&mesh, &p);
        image::save_buffer(
            d.join("squirrel_hull.png"),
            &px,
            p.width as u32,
            p.height as u32,
            image::ExtendedColorType::Rgb8,
        )
        .unwrap();
    }
    assert!(st.watertight);
    // Plausible size: the hull fills a fair part of its box (a squirrel, not a slab or a shell).
    let box_vol = (hull.dims[0] * hull.dims[1] * hull.dims[2]) as f64 * hull.step.powi(3);
    let fill = st.volume / box_vol;
    println!("hull fills {fill:.3} of its box");
    assert!((0.1..0.7).contains(&fill), "fill {fill}");
    // The data set ships its own carving (assets/squirrel.stl): compare when it shares the frame.
    let stl = dir.join("squirrel.stl");
    if stl.is_file() {
        let reference = pomona::io::read_mesh(&stl).unwrap();
        let rs = mesh_stats(&reference);
        let d = pomona::reconstruct::metrics::mesh_distances(&mesh, &reference, 20_000, 3).unwrap();
        println!(
            "squirrel.stl: {} v / {} f, V = {:.1}, A = {:.1}, watertight {}; Chamfer-L1 {:.3}, Hausdorff {:.3}, HD95 {:.3}",
            rs.vertices,
            rs.faces,
            rs.volume,
            rs.area,
            rs.watertight,
            d.chamfer_l1,
            d.hausdorff,
            d.hd95
        );
        // Same frame and units: within 3 % of the hull's extent on average, 10 % in volume.
        let extent = hull.step * hull.dims.iter().copied().max().unwrap_or(1) as f64;
        assert!(
            d.chamfer_l1 < 0.03 * extent,
            "Chamfer {} vs extent {extent}",
            d.chamfer_l1
        );
        assert!((st.volume - rs.volume).abs() / rs.volume < 0.1);
    }
    let mut ious = Vec::new();
    for (m, c) in masks.iter().zip(&cams) {
        ious.push(reproject(&hull, c, w, h).iou(m));
    }
    let min = ious.iter().copied().fold(1.0, f64::min);
    let mean = ious.iter().sum::<f64>() / ious.len() as f64;
    println!("reprojection IoU: mean {mean:.4}, min {min:.4}");
    assert!(min > 0.9, "reprojection IoU {min}");
}
