//! The rasterizer against hand-computed frames: coverage, depth, labels, clipping, lighting.

use super::*;
use crate::render::texture::Texture;
use nalgebra::{Translation3, UnitQuaternion};

fn camera() -> Intrinsics {
    Intrinsics::pinhole(64, 48, 50.0, 50.0, 32.0, 24.0)
}

/// A wall at depth `z` facing the camera at the origin.
fn wall(z: f64, label: u16) -> Mesh {
    Mesh::quad(
        [
            Point3::new(-5.0, -5.0, z),
            Point3::new(-5.0, 5.0, z),
            Point3::new(5.0, 5.0, z),
            Point3::new(5.0, -5.0, z),
        ],
        Material::new(
            [0.8, 0.6, 0.4],
            Texture::Noise {
                scale: 0.1,
                amplitude: 0.2,
            },
            label,
        ),
    )
}

#[test]
fn a_wall_in_front_fills_the_image_at_its_depth() {
    let frame = render(
        &[&wall(2.0, 7)],
        &Lighting::default(),
        &camera(),
        &Pose::identity(),
    );
    assert!(
        frame
            .depth
            .as_slice()
            .iter()
            .all(|&z| (z - 2.0).abs() < 1e-5)
    );
    assert!(frame.labels.as_slice().iter().all(|&l| l == 7));
}

#[test]
fn back_faces_are_culled_unless_asked_not_to() {
    let mut away = wall(2.0, 4);
    for t in &mut away.triangles {
        t.indices.swap(1, 2);
    }
    let culled = render(&[&away], &Lighting::default(), &camera(), &Pose::identity());
    assert!(
        culled
            .labels
            .as_slice()
            .iter()
            .all(|&l| l == LABEL_BACKGROUND)
    );
    let settings = RenderSettings {
        cull_back_faces: false,
        ..RenderSettings::default()
    };
    let both = render_with(
        &[&away],
        &Lighting::default(),
        &camera(),
        &Pose::identity(),
        &settings,
    );
    assert!(both.labels.as_slice().iter().all(|&l| l == 4));
    // Lit the same from either side: the shading normal faces the viewer.
    let front = render(
        &[&wall(2.0, 4)],
        &Lighting::default(),
        &camera(),
        &Pose::identity(),
    );
    assert_eq!(front.rgb, both.rgb);
}

#[test]
fn nearer_surfaces_win_the_depth_test_in_any_order() {
    let near = Mesh::box_between(
        Point3::new(-0.2, -0.2, 1.0),
        Point3::new(0.2, 0.2, 1.2),
        Material::plain([1.0; 3], 3),
    );
    let far = wall(3.0, 9);
    for meshes in [[&near, &far], [&far, &near]] {
        let frame = render(&meshes, &Lighting::default(), &camera(), &Pose::identity());
        assert_eq!(frame.labels.get(32, 24), Some(3));
        assert!((frame.depth.get(32, 24).unwrap() - 1.0).abs() < 1e-5);
        assert_eq!(frame.labels.get(1, 1), Some(9));
    }
}

#[test]
fn geometry_behind_the_camera_is_clipped_not_mirrored() {
    // A floor under the camera reaching behind it: visible only in the lower half.
    let floor = Mesh::quad(
        [
            Point3::new(-5.0, 1.0, -5.0),
            Point3::new(5.0, 1.0, -5.0),
            Point3::new(5.0, 1.0, 5.0),
            Point3::new(-5.0, 1.0, 5.0),
        ],
        Material::plain([0.5; 3], 2),
    );
    let frame = render(
        &[&floor],
        &Lighting::default(),
        &camera(),
        &Pose::identity(),
    );
    assert_eq!(frame.labels.get(32, 5), Some(LABEL_BACKGROUND));
    assert_eq!(frame.labels.get(32, 40), Some(2));
    assert!(frame.depth.get(32, 5).unwrap().is_infinite());
}

#[test]
fn unprojected_depth_lands_on_a_tilted_plane() {
    let t_cw = Pose::from_parts(
        Translation3::new(0.1, -0.05, 0.3),
        UnitQuaternion::from_euler_angles(0.2, -0.3, 0.1),
    );
    let plane = Mesh::quad(
        [
            Point3::new(-20.0, -20.0, 2.0 - 20.0 / 6.0),
            Point3::new(-20.0, 20.0, 2.0 - 20.0 / 6.0),
            Point3::new(20.0, 20.0, 2.0 + 20.0 / 6.0),
            Point3::new(20.0, -20.0, 2.0 + 20.0 / 6.0),
        ],
        Material::plain([0.5; 3], 1),
    );
    let frame = render(&[&plane], &Lighting::default(), &camera(), &t_cw);
    let t_wc = t_cw.inverse();
    for (x, y) in [(3, 4), (32, 24), (60, 40), (10, 45)] {
        let world = t_wc * frame.camera_point(x, y).expect("plane covers the view");
        // The plane z = 2 + (x / 6).
        assert!((world.z - (2.0 + world.x / 6.0)).abs() < 1e-4, "{world}");
    }
}
