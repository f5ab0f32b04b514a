//! Orbit, pan and zoom of the scene's camera (`camera.eye/target/up`), in pixels of the window.
//! Pure math on [`Camera`]: the saved scene keeps exactly the view the window shows.

use glam::DVec3;

use crate::scene::Camera;

/// Radians of orbit per pixel of drag: a drag across the full height turns by about pi.
const ORBIT_RAD_PER_PIXEL: f64 = std::f64::consts::PI / 600.0;
/// Distance factor per wheel step (one notch in zooms in by 15 %).
const ZOOM_PER_STEP: f64 = 0.85;
/// The eye keeps at least this angle from the up axis, so `up` never becomes parallel to the
/// view direction (the scene would be rejected).
const MIN_POLAR_RAD: f64 = 0.02;
/// Closest and farthest eye-to-target distances (world units; the volume's half-size is 1).
const DISTANCE_RANGE: (f64, f64) = (0.05, 100.0);

fn rotate(v: DVec3, axis: DVec3, angle: f64) -> DVec3 {
    glam::DQuat::from_axis_angle(axis.normalize(), angle) * v
}

/// Orbits the eye around the target: a drag right turns the object right, a drag down tilts
/// its top towards the viewer.
pub fn orbit(camera: &mut Camera, dx: f64, dy: f64) {
    let target = DVec3::from(camera.target);
    let up = DVec3::from(camera.up).normalize();
    let mut offset = DVec3::from(camera.eye) - target;
    offset = rotate(offset, up, -dx * ORBIT_RAD_PER_PIXEL);
    let right = (-offset).cross(up).normalize();
    let tilted = rotate(offset, right, -dy * ORBIT_RAD_PER_PIXEL);
    // Keep the eye off the up axis (the polar angle stays in [MIN, pi - MIN]).
    let polar = tilted.angle_between(up);
    if polar > MIN_POLAR_RAD && polar < std::f64::consts::PI - MIN_POLAR_RAD {
        offset = tilted;
    }
    camera.eye = (target + offset).to_array();
}

/// Pans eye and target together so the point under the cursor follows it (at the target's
/// depth) for a window `height_px` pixels high.
pub fn pan(camera: &mut Camera, dx: f64, dy: f64, height_px: f64) {
    let eye = DVec3::from(camera.eye);
    let target = DVec3::from(camera.target);
    let forward = target - eye;
    let distance = forward.length();
    let right = forward.cross(DVec3::from(camera.up)).normalize();
    let true_up = right.cross(forward.normalize());
    let world_per_px =
        2.0 * distance * (camera.fov_y_deg.to_radians() / 2.0).tan() / height_px.max(1.0);
    let shift = (-dx * right + dy * true_up) * world_per_px;
    camera.eye = (eye + shift).to_array();
    camera.target = (target + shift).to_array();
}

/// Moves the eye towards the target by [`ZOOM_PER_STEP`] per positive wheel step (away for
/// negative ones), within [`DISTANCE_RANGE`].
pub fn zoom(camera: &mut Camera, steps: f64) {
    let target = DVec3::from(camera.target);
    let offset = DVec3::from(camera.eye) - target;
    let distance =
        (offset.length() * ZOOM_PER_STEP.powf(steps)).clamp(DISTANCE_RANGE.0, DISTANCE_RANGE.1);
    camera.eye = (target + offset.normalize() * distance).to_array();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn distance(c: &Camera) -> f64 {
        (DVec3::from(c.eye) - DVec3::from(c.target)).length()
    }

    #[test]
    fn orbit_keeps_distance_and_turns_the_right_way() {
        let mut c = Camera::default();
        orbit(&mut c, 100.0, 0.0);
        assert!((distance(&c) - 3.5).abs() < 1e-9);
        // A drag to the right moves the eye to the left (the object turns right).
        assert!(c.eye[0] < 0.0, "{:?}", c.eye);
        let mut c = Camera::default();
        orbit(&mut c, 0.0, 100.0);
        assert!(c.eye[1] > 0.0, "a drag down lifts the eye: {:?}", c.eye);
    }

    #[test]
    fn orbit_never_reaches_the_pole() {
        let mut c = Camera::default();
        for _ in 0..100 {
            orbit(&mut c, 0.0, 100.0);
        }
        let offset = DVec3::from(c.eye) - DVec3::from(c.target);
        assert!(offset.angle_between(DVec3::Y) >= MIN_POLAR_RAD * 0.99);
        let mut scene = crate::scene::Scene {
            camera: c,
            ..Default::default()
        };
        scene.volume.synthetic = crate::scene::Scene::builtin_default().volume.synthetic;
        scene.validate().expect("still a valid camera");
    }

    #[test]
    fn pan_moves_eye_and_target_together() {
        let mut c = Camera::default();
        pan(&mut c, 10.0, -5.0, 512.0);
        assert!((distance(&c) - 3.5).abs() < 1e-9);
        assert!(c.target[0] < 0.0 && c.target[1] < 0.0, "{:?}", c.target);
    }

    #[test]
    fn zoom_in_gets_closer_and_is_bounded() {
        let mut c = Camera::default();
        zoom(&mut c, 1.0);
        assert!((distance(&c) - 3.5 * 0.85).abs() < 1e-9);
        zoom(&mut c, 1000.0);
        assert!((distance(&c) - DISTANCE_RANGE.0).abs() < 1e-9);
        zoom(&mut c, -1000.0);
        assert!((distance(&c) - DISTANCE_RANGE.1).abs() < 1e-9);
    }
}
