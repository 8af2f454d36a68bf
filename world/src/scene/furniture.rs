//! Builders for cabinet carcasses, drawers, doors and bar handles. Cabinet fronts face +y in the
//! world frame (z up); a front's back face lies on the plane `y = 0`.

use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::articulation::{ArticulatedPart, Handle, Joint, JointKind, PartKind};
use super::labels;
use super::palette::Palette;
use crate::render::{Material, Mesh};
use zm_core::pose::Pose;

/// Board thickness of carcasses and drawer boxes.
pub const PANEL: f64 = 0.018;
/// Thickness of drawer fronts and doors.
pub const FRONT: f64 = 0.02;
/// The gap left around each front.
pub const GAP: f64 = 0.003;

/// The vertical span `[bottom, top]` and horizontal span `[left, right]` of a cabinet opening.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Opening {
    pub left: f64,
    pub right: f64,
    pub bottom: f64,
    pub top: f64,
}

impl Opening {
    pub fn width(&self) -> f64 {
        self.right - self.left
    }

    pub fn height(&self) -> f64 {
        self.top - self.bottom
    }

    fn centre_x(&self) -> f64 {
        0.5 * (self.left + self.right)
    }

    fn centre_z(&self) -> f64 {
        0.5 * (self.bottom + self.top)
    }
}

/// Style choices for one handle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandleStyle {
    pub length: f64,
    pub thickness: f64,
    pub standoff: f64,
}

/// A hollow cabinet box (sides, bottom, top, back) `depth` deep behind the opening.
pub fn carcass(opening: &Opening, depth: f64, palette: &Palette) -> Mesh {
    let outside = with_label(palette.carcass, labels::FURNITURE);
    let inside = with_label(palette.interior, labels::FURNITURE);
    let Opening {
        left,
        right,
        bottom,
        top,
    } = *opening;
    let back = -depth;
    let mut mesh = Mesh::new();
    let boards = [
        ([left, back, bottom], [left + PANEL, 0.0, top], outside),
        ([right - PANEL, back, bottom], [right, 0.0, top], outside),
        ([left, back, bottom], [right, 0.0, bottom + PANEL], inside),
        ([left, back, top - PANEL], [right, 0.0, top], inside),
        ([left, back, bottom], [right, back + PANEL, top], inside),
    ];
    for (min, max, material) in boards {
        mesh.append(&Mesh::box_between(
            Point3::from(min),
            Point3::from(max),
            material,
        ));
    }
    mesh
}

/// A shelf board across a carcass at height `z`.
pub fn shelf(opening: &Opening, depth: f64, z: f64, palette: &Palette) -> Mesh {
    Mesh::box_between(
        Point3::new(opening.left + PANEL, -depth + PANEL, z - PANEL / 2.0),
        Point3::new(opening.right - PANEL, -0.01, z + PANEL / 2.0),
        with_label(palette.interior, labels::FURNITURE),
    )
}

/// A drawer filling `opening`, sliding out along +y up to `travel_fraction` of its box depth.
/// `index` is the part's index in the kitchen (it decides the labels).
pub fn drawer(
    opening: &Opening,
    depth: f64,
    travel_fraction: f64,
    style: HandleStyle,
    palette: &Palette,
    index: usize,
) -> ArticulatedPart {
    let (w, h) = (opening.width(), opening.height());
    let body = with_label(palette.fronts, labels::part(index));
    let inside = with_label(palette.interior, labels::part(index));
    // The part frame: world-aligned, at the centre of the front's back face.
    let mut mesh = Mesh::box_between(
        Point3::new(-w / 2.0 + GAP, 0.0, -h / 2.0 + GAP),
        Point3::new(w / 2.0 - GAP, FRONT, h / 2.0 - GAP),
        body,
    );
    let box_depth = (depth - 0.05).max(0.1);
    let (inner_half, floor, wall_top) = (w / 2.0 - PANEL - 0.012, -h / 2.0 + 0.03, h / 2.0 - 0.04);
    let boards = [
        (
            [-inner_half, -box_depth, floor],
            [-inner_half + PANEL, 0.0, wall_top],
        ),
        (
            [inner_half - PANEL, -box_depth, floor],
            [inner_half, 0.0, wall_top],
        ),
        (
            [-inner_half, -box_depth, floor],
            [inner_half, 0.0, floor + PANEL],
        ),
        (
            [-inner_half, -box_depth, floor],
            [inner_half, -box_depth + PANEL, wall_top],
        ),
    ];
    for (min, max) in boards {
        mesh.append(&Mesh::box_between(
            Point3::from(min),
            Point3::from(max),
            inside,
        ));
    }
    // A horizontal bar in the upper part of tall drawers, centred on short ones.
    let handle_z = (h / 2.0 - 0.07).min(0.0);
    let t_part_handle = handle_frame(
        Point3::new(0.0, FRONT + style.standoff, handle_z),
        Vector3::x(),
        Vector3::y(),
    );
    let handle = Handle {
        t_part_handle,
        length: style.length.min(w - 0.06),
        thickness: style.thickness,
        standoff: style.standoff,
    };
    mesh.append(&handle_mesh(
        &handle,
        with_label(palette.handle, labels::handle(index)),
    ));
    let rest_pose = Pose::translation(opening.centre_x(), 0.0, opening.centre_z());
    ArticulatedPart {
        name: format!("drawer_{index}"),
        kind: PartKind::Drawer,
        joint: Joint {
            kind: JointKind::Prismatic,
            axis: Vector3::y_axis(),
            pivot: rest_pose * Point3::origin(),
            lower: 0.0,
            upper: travel_fraction * box_depth,
        },
        rest_pose,
        mesh,
        handle,
        front_normal: Vector3::y_axis(),
        front_size: [w - 2.0 * GAP, h - 2.0 * GAP],
    }
}

/// A door covering `opening`, hinged on its left or right vertical edge, opening outward up to
/// `max_angle` radians.
pub fn door(
    opening: &Opening,
    hinge_on_left: bool,
    max_angle: f64,
    style: HandleStyle,
    palette: &Palette,
    index: usize,
) -> ArticulatedPart {
    let (w, h) = (opening.width(), opening.height());
    // +1 when the panel extends towards +x from its hinge.
    let side = if hinge_on_left { 1.0 } else { -1.0 };
    let body = with_label(palette.fronts, labels::part(index));
    // The part frame: world-aligned, on the hinge line at the door's mid-height.
    let (near, far) = (GAP, w - GAP);
    let mut mesh = Mesh::box_between(
        Point3::new((side * near).min(side * far), 0.0, -h / 2.0 + GAP),
        Point3::new((side * near).max(side * far), FRONT, h / 2.0 - GAP),
        body,
    );
    let handle_z = (h / 2.0 - 0.06 - style.length / 2.0).max(0.0);
    let t_part_handle = handle_frame(
        Point3::new(side * (w - 0.05), FRONT + style.standoff, handle_z),
        Vector3::z(),
        Vector3::y(),
    );
    let handle = Handle {
        t_part_handle,
        length: style.length.min(h - 0.08),
        thickness: style.thickness,
        standoff: style.standoff,
    };
    mesh.append(&handle_mesh(
        &handle,
        with_label(palette.handle, labels::handle(index)),
    ));
    let hinge_x = if hinge_on_left {
        opening.left
    } else {
        opening.right
    };
    let rest_pose = Pose::translation(hinge_x, 0.0, opening.centre_z());
    ArticulatedPart {
        name: format!("door_{index}"),
        kind: PartKind::Door,
        joint: Joint {
            kind: JointKind::Revolute,
            // Right-hand rule: +z turns a panel extending towards +x out towards +y.
            axis: if hinge_on_left {
                Vector3::z_axis()
            } else {
                -Vector3::z_axis()
            },
            pivot: rest_pose * Point3::origin(),
            lower: 0.0,
            upper: max_angle,
        },
        rest_pose,
        mesh,
        handle,
        front_normal: Vector3::y_axis(),
        front_size: [w - 2.0 * GAP, h - 2.0 * GAP],
    }
}

/// A static door front (for wall cabinets) with a vertical bar handle, in the world frame.
pub fn static_front(
    opening: &Opening,
    handle_at_left: bool,
    style: HandleStyle,
    palette: &Palette,
) -> Mesh {
    let h = opening.height();
    let mut mesh = Mesh::box_between(
        Point3::new(opening.left + GAP, 0.0, opening.bottom + GAP),
        Point3::new(opening.right - GAP, FRONT, opening.top - GAP),
        with_label(palette.fronts, labels::FURNITURE),
    );
    let x = if handle_at_left {
        opening.left + 0.05
    } else {
        opening.right - 0.05
    };
    let handle = Handle {
        t_part_handle: handle_frame(
            Point3::new(
                x,
                FRONT + style.standoff,
                opening.bottom + (0.06 + style.length / 2.0).min(h / 2.0),
            ),
            Vector3::z(),
            Vector3::y(),
        ),
        length: style.length.min(h - 0.08),
        thickness: style.thickness,
        standoff: style.standoff,
    };
    mesh.append(&handle_mesh(
        &handle,
        with_label(palette.handle, labels::FURNITURE),
    ));
    mesh
}

/// The handle frame at `origin` with x along `along` and z along `outward` (both unit, normal to
/// each other).
fn handle_frame(origin: Point3<f64>, along: Vector3<f64>, outward: Vector3<f64>) -> Pose {
    let y = outward.cross(&along);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[along, y, outward]));
    Pose::from_parts(
        Translation3::from(origin.coords),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// A bar on two posts, in the frame the handle's pose is given in.
fn handle_mesh(handle: &Handle, material: Material) -> Mesh {
    let t = handle.thickness;
    let half = handle.length / 2.0;
    // In the handle frame: the bar along x at the origin, the posts reaching back (−z) to the front.
    let mut local = Mesh::box_between(
        Point3::new(-half, -t / 2.0, -t / 2.0),
        Point3::new(half, t / 2.0, t / 2.0),
        material,
    );
    for x in [-half + t, half - 2.0 * t] {
        local.append(&Mesh::box_between(
            Point3::new(x, -t / 2.0, -handle.standoff),
            Point3::new(x + t, t / 2.0, -t / 2.0),
            material,
        ));
    }
    local.transformed(&handle.t_part_handle)
}

fn with_label(material: Material, label: u16) -> Material {
    Material { label, ..material }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn opening() -> Opening {
        Opening {
            left: 0.0,
            right: 0.5,
            bottom: 0.1,
            top: 0.8,
        }
    }

    fn style() -> HandleStyle {
        HandleStyle {
            length: 0.15,
            thickness: 0.012,
            standoff: 0.03,
        }
    }

    #[test]
    fn drawer_handle_stands_off_the_front_and_slides_with_the_joint() {
        let palette = Palette::random(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        let d = drawer(&opening(), 0.6, 0.8, style(), &palette, 0);
        let closed = d.handle_pose(0.0);
        assert!((closed.translation.y - (FRONT + 0.03)).abs() < 1e-12);
        let open = d.handle_pose(d.joint.upper);
        assert!(
            (open.translation.vector - closed.translation.vector - Vector3::y() * d.joint.upper)
                .norm()
                < 1e-12
        );
        // Handle z axis points out of the front.
        assert!((closed.rotation * Vector3::z() - Vector3::y()).norm() < 1e-12);
    }

    #[test]
    fn doors_swing_outwards_for_either_hinge_side() {
        let palette = Palette::random(&mut rand_chacha::ChaCha8Rng::seed_from_u64(2));
        for hinge_on_left in [true, false] {
            let d = door(&opening(), hinge_on_left, 1.8, style(), &palette, 1);
            let closed = d.handle_pose(0.0).translation.vector;
            let open = d.handle_pose(1.2).translation.vector;
            assert!(
                open.y > closed.y + 0.2,
                "door does not open outwards: {closed} -> {open}"
            );
            // The handle keeps its distance to the hinge line.
            let pivot = d.joint.pivot.coords;
            let radius = |p: Vector3<f64>| ((p - pivot).xy()).norm();
            assert!((radius(open) - radius(closed)).abs() < 1e-9);
        }
    }
}
