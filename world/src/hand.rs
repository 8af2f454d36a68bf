//! The human hand as the world sees it when it holds a part: where its grip sits in the wrist
//! frame, shared by the hand that films the skills and the robot that retargets them.
//!
//! The wrist frame is the official ZeroMimic wrist frame: z runs from the wrist along the fingers,
//! x points to the thumb (radial) side of a right hand, y out of the back of the hand; the palm
//! faces −y.

/// Where a closed power grasp holds a bar, in the wrist frame: inside the curled fingers, on the
/// palm side, at knuckle distance.
pub const GRASP_POINT: [f64; 3] = [0.0, -0.03, 0.075];
