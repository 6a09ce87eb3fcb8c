//! Previews of the shipped CMU walk (repository data/): a contact sheet whose every cell shows an
//! upright figure filling the cell, and the same still rendered from the BVH and from our own
//! GLB export of it read back with `gltf_import` (the `render IN.glb` path).

use sinmdm::motion::gltf::{ExportClip, ExportOptions, to_glb_bytes};
use sinmdm::motion::render::{self, RenderOptions, View};
use sinmdm::motion::{Clip, bvh, gltf_import, units};
use std::path::Path;

fn cmu_walk() -> Clip {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/cmu_12_01_walk.bvh");
    let (motion, _) = bvh::read_file(&path, &Default::default()).unwrap();
    units::to_clip(&motion, &Default::default()).unwrap().0
}

/// Rows of a cell that hold figure pixels (anything far from the light background colours).
fn ink_rows(img: &render::Image, x0: u32, x1: u32, y0: u32, y1: u32) -> (u32, u32) {
    let paper = |p: [u8; 3]| p.iter().all(|&v| v > 190);
    let rows: Vec<u32> = (y0..y1)
        .filter(|&y| (x0..x1).any(|x| !paper(img.pixel(x, y).unwrap())))
        .collect();
    (*rows.first().unwrap_or(&y0), *rows.last().unwrap_or(&y0))
}

#[test]
fn cmu_walk_sheet_cells_are_filled_by_an_upright_figure() {
    let clip = cmu_walk();
    let img = render::render_sheet(
        &[&clip],
        4,
        &RenderOptions {
            height: Some(240),
            ..RenderOptions::default()
        },
    )
    .unwrap();
    // Four cells of a side-on walk are narrow: one row.
    let w = img.width() / 4;
    println!("sheet {}×{}", img.width(), img.height());
    for c in 0..4 {
        let bar = 5;
        let (top, bottom) = ink_rows(&img, c * w + 3, (c + 1) * w - 3, 2, img.height() - bar - 1);
        let fill = f64::from(bottom - top) / f64::from(img.height());
        println!(
            "cell {c}: figure rows {top}..{bottom} ({:.0}%)",
            100.0 * fill
        );
        assert!(fill > 0.75, "cell {c} is filled {fill}");
    }
}

#[test]
fn glb_input_renders_like_the_bvh_it_came_from() {
    let clip = cmu_walk();
    let glb = to_glb_bytes(
        &[ExportClip {
            clip: &clip,
            name: "walk".into(),
            root_offset: Default::default(),
        }],
        &ExportOptions::default(),
    )
    .unwrap();
    let back = gltf_import::from_slice(&glb, None, Path::new("walk.glb")).unwrap();
    assert_eq!(back.clip.frame_count(), clip.frame_count());
    let opts = RenderOptions {
        view: Some(View::SIDE),
        height: Some(160),
        ..RenderOptions::default()
    };
    let a = render::render_still(&[&clip], 1.0, &opts).unwrap();
    let b = render::render_still(&[&back.clip], 1.0, &opts).unwrap();
    assert_eq!((a.width(), a.height()), (b.width(), b.height()));
    let differing = a
        .rgba()
        .chunks(4)
        .zip(b.rgba().chunks(4))
        .filter(|(p, q)| p.iter().zip(q.iter()).any(|(x, y)| x.abs_diff(*y) > 24))
        .count();
    let share = differing as f64 / (a.width() * a.height()) as f64;
    println!(
        "BVH vs GLB still: {differing} pixels differ ({:.3}%)",
        100.0 * share
    );
    assert!(share < 0.002, "{share}");
}
