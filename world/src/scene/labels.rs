//! The label scheme every renderer user shares: which scene element a pixel of a label map shows.

use crate::render::LABEL_BACKGROUND;

/// Floor, walls and ceiling.
pub const ROOM: u16 = 1;
/// Static furniture: carcasses, the counter top, wall cabinets.
pub const FURNITURE: u16 = 2;
/// Loose objects on the counter.
pub const OBJECT: u16 = 3;
/// The free object a skill moves (the one held).
pub const HELD: u16 = 4;
/// The part of the held object a hand or gripper takes it by (the simulator labels it as the
/// furniture's handles are labelled: the task's affordance region).
pub const GRASPABLE: u16 = 5;
/// The synthetic human hand and forearm.
pub const HAND: u16 = 10;
/// A robot arm or gripper.
pub const ROBOT: u16 = 11;

const PART_BASE: u16 = 16;

/// The label of articulated part `index`'s body (drawer box and front, door panel).
pub fn part(index: usize) -> u16 {
    PART_BASE + 2 * index as u16
}

/// The label of articulated part `index`'s handle.
pub fn handle(index: usize) -> u16 {
    part(index) + 1
}

/// What a label names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LabelKind {
    Background,
    Room,
    Furniture,
    Object,
    Held,
    Graspable,
    Hand,
    Robot,
    Part(usize),
    Handle(usize),
    Other(u16),
}

pub fn decode(label: u16) -> LabelKind {
    match label {
        LABEL_BACKGROUND => LabelKind::Background,
        ROOM => LabelKind::Room,
        FURNITURE => LabelKind::Furniture,
        OBJECT => LabelKind::Object,
        HELD => LabelKind::Held,
        GRASPABLE => LabelKind::Graspable,
        HAND => LabelKind::Hand,
        ROBOT => LabelKind::Robot,
        l if l >= PART_BASE => {
            let index = usize::from((l - PART_BASE) / 2);
            if (l - PART_BASE).is_multiple_of(2) {
                LabelKind::Part(index)
            } else {
                LabelKind::Handle(index)
            }
        }
        other => LabelKind::Other(other),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_and_handle_labels_decode_back() {
        for i in 0..20 {
            assert_eq!(decode(part(i)), LabelKind::Part(i));
            assert_eq!(decode(handle(i)), LabelKind::Handle(i));
        }
        assert_eq!(decode(HAND), LabelKind::Hand);
    }
}
