//! Camera rays and the model transform (SPEC §2–3), in f64.
//!
//! Names carry their frame: `eye_world`, `dir_unit`, `unit_from_world`. The GPU passes receive
//! these as f32 through [`crate::render::params`]; the CPU reference uses them directly.

use glam::{DMat3, DMat4, DVec3};

use super::{Camera, Scene};

/// Everything a ray needs, derived once per frame from a scene and the volume's extent.
#[derive(Clone, Debug)]
pub struct View {
    /// Camera position (world).
    pub eye_world: DVec3,
    /// Forward, right and true-up unit vectors (world).
    pub forward: DVec3,
    /// Right (world).
    pub right: DVec3,
    /// True up `right × forward` (world).
    pub up: DVec3,
    /// `tan(fov_y / 2)`.
    pub tan_half_fov: f64,
    /// `width / height`.
    pub aspect: f64,
    /// Image size.
    pub width: u32,
    /// Image size.
    pub height: u32,
    /// World = `world_from_unit` * U.
    pub world_from_unit: DMat4,
    /// The inverse.
    pub unit_from_world: DMat4,
}

impl View {
    /// Builds the view of `scene` for a volume whose box half-extent is `extent`.
    pub fn new(scene: &Scene, extent: [f64; 3]) -> View {
        let c = &scene.camera;
        let eye_world = DVec3::from(c.eye);
        let forward = (DVec3::from(c.target) - eye_world).normalize();
        let right = forward.cross(DVec3::from(c.up)).normalize();
        let up = right.cross(forward);
        let world_from_unit = world_from_unit(scene, extent);
        View {
            eye_world,
            forward,
            right,
            up,
            tan_half_fov: (c.fov_y_deg.to_radians() / 2.0).tan(),
            aspect: f64::from(c.width) / f64::from(c.height),
            width: c.width,
            height: c.height,
            world_from_unit,
            unit_from_world: world_from_unit.inverse(),
        }
    }

    /// The unit world direction through the centre of pixel `(px, py)`, `py = 0` at the top.
    pub fn dir_world(&self, px: u32, py: u32) -> DVec3 {
        let x = (2.0 * (f64::from(px) + 0.5) / f64::from(self.width) - 1.0)
            * self.tan_half_fov
            * self.aspect;
        let y = (1.0 - 2.0 * (f64::from(py) + 0.5) / f64::from(self.height)) * self.tan_half_fov;
        (self.forward + x * self.right + y * self.up).normalize()
    }

    /// The camera position in U.
    pub fn eye_unit(&self) -> DVec3 {
        self.unit_from_world.transform_point3(self.eye_world)
    }

    /// The model's linear part M (world from unit, without translation).
    pub fn linear(&self) -> DMat3 {
        DMat3::from_mat4(self.world_from_unit)
    }

    /// `M^-T`, which carries gradients (normals) from U to the world.
    pub fn normal_from_unit(&self) -> DMat3 {
        self.linear().inverse().transpose()
    }
}

/// `T * R * S(scale * e)`, with R about X first, then Y, then Z.
pub fn world_from_unit(scene: &Scene, extent: [f64; 3]) -> DMat4 {
    let m = &scene.model;
    let [rx, ry, rz] = m.rotation_deg.map(f64::to_radians);
    let rotation =
        DMat4::from_rotation_z(rz) * DMat4::from_rotation_y(ry) * DMat4::from_rotation_x(rx);
    DMat4::from_translation(DVec3::from(m.translation))
        * rotation
        * DMat4::from_scale(DVec3::from(extent) * m.scale)
}

/// Slab test of the ray `origin + t dir` against U = [-1, 1]^3.
///
/// Returns `(t_enter, t_exit)` with `t_enter = max(t_near, 0)` (a camera inside the box starts
/// at 0), or `None` when the ray misses or the box is behind it. `dir` need not be unit length:
/// `t` is in whatever unit `dir` was scaled by (world distance when `dir = M^-1 dir_world`).
pub fn intersect_unit_box(origin: DVec3, dir: DVec3) -> Option<(f64, f64)> {
    let mut t_near = f64::NEG_INFINITY;
    let mut t_far = f64::INFINITY;
    for axis in 0..3 {
        let (o, d) = (origin[axis], dir[axis]);
        if d == 0.0 {
            // Parallel to this slab: inside it or never.
            if !(-1.0..=1.0).contains(&o) {
                return None;
            }
            continue;
        }
        let (a, b) = ((-1.0 - o) / d, (1.0 - o) / d);
        t_near = t_near.max(a.min(b));
        t_far = t_far.min(a.max(b));
    }
    let t_enter = t_near.max(0.0);
    (t_enter < t_far).then_some((t_enter, t_far))
}

/// The jitter offset `j` in [0, 1) for pixel `(px, py)`: interleaved gradient noise (SPEC §3).
pub fn jitter(px: u32, py: u32) -> f64 {
    super::jitter::ign(px, py)
}

/// The smallest angle between the view direction and the up axis an orbit may reach.
const MIN_POLAR_DEG: f64 = 0.5;

/// Moves the eye around the target: `azimuth_deg` about the up axis (positive: the camera
/// moves to its right), then `elevation_deg` towards the up axis, then the distance divided by
/// `zoom`. Target, up and field of view are kept.
///
/// # Errors
/// A message when the eye would end up on the up axis (the view direction and `up` parallel),
/// or the camera already looks along it.
pub fn orbit(
    camera: &mut Camera,
    azimuth_deg: f64,
    elevation_deg: f64,
    zoom: f64,
) -> Result<(), String> {
    let target = DVec3::from(camera.target);
    let up = DVec3::from(camera.up).normalize();
    let offset = DVec3::from(camera.eye) - target;
    let turned = glam::DQuat::from_axis_angle(up, azimuth_deg.to_radians()) * offset;
    let axis = turned.cross(up);
    if axis.length() < 1e-12 {
        return Err("the camera looks along its up axis: no direction to orbit".into());
    }
    let raised =
        glam::DQuat::from_axis_angle(axis.normalize(), elevation_deg.to_radians()) * turned;
    let polar = raised.angle_between(up).to_degrees();
    let before = offset.angle_between(up).to_degrees();
    if !(MIN_POLAR_DEG..=180.0 - MIN_POLAR_DEG).contains(&polar)
        || (elevation_deg.abs() >= 180.0)
        || (elevation_deg > 0.0 && elevation_deg > before - MIN_POLAR_DEG)
        || (elevation_deg < 0.0 && -elevation_deg > 180.0 - before - MIN_POLAR_DEG)
    {
        return Err(format!(
            "{elevation_deg} degrees would put the camera on its up axis: this camera's \
             elevation can change by {:.1} to {:.1}",
            -(180.0 - before - MIN_POLAR_DEG),
            before - MIN_POLAR_DEG
        ));
    }
    camera.eye = (target + raised / zoom).to_array();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orbit_turns_raises_and_zooms_around_the_target() {
        let mut camera = Camera::default();
        orbit(&mut camera, 90.0, 0.0, 1.0).unwrap();
        assert!((DVec3::from(camera.eye) - DVec3::new(3.5, 0.0, 0.0)).length() < 1e-9);
        orbit(&mut camera, 0.0, 30.0, 2.0).unwrap();
        let eye = DVec3::from(camera.eye);
        assert!((eye.length() - 1.75).abs() < 1e-9);
        assert!((eye.y - 1.75 * 0.5).abs() < 1e-9, "{eye}");
        assert!(orbit(&mut camera, 0.0, 60.0, 1.0).is_err());
        assert!(orbit(&mut camera, 0.0, -100.0, 1.0).is_ok());
    }

    #[test]
    fn centre_ray_looks_at_target() {
        let scene = Scene::default();
        let view = View::new(&scene, [1.0; 3]);
        // An even image has no centre pixel: the four around it are symmetric.
        let d = view.dir_world(255, 255) + view.dir_world(256, 256);
        assert!((d.normalize() - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-12);
        // py = 0 is the top row: its rays point up.
        assert!(view.dir_world(256, 0).y > 0.0);
        assert!(view.dir_world(511, 256).x > 0.0);
    }

    #[test]
    fn box_entry_and_exit() {
        let (t0, t1) =
            intersect_unit_box(DVec3::new(0.0, 0.0, 3.0), DVec3::new(0.0, 0.0, -1.0)).unwrap();
        assert!((t0 - 2.0).abs() < 1e-12 && (t1 - 4.0).abs() < 1e-12);
        // Inside: starts at 0.
        let (t0, t1) = intersect_unit_box(DVec3::ZERO, DVec3::X).unwrap();
        assert_eq!((t0, t1), (0.0, 1.0));
        // Behind and beside.
        assert!(intersect_unit_box(DVec3::new(0.0, 0.0, 3.0), DVec3::Z).is_none());
        assert!(
            intersect_unit_box(DVec3::new(0.0, 2.0, 3.0), DVec3::new(0.0, 0.0, -1.0)).is_none()
        );
        // Scaled direction: t is in the direction's units.
        let (t0, _) =
            intersect_unit_box(DVec3::new(0.0, 0.0, 3.0), DVec3::new(0.0, 0.0, -2.0)).unwrap();
        assert!((t0 - 1.0).abs() < 1e-12);
    }

    #[test]
    fn model_maps_unit_cube_with_extent_rotation_and_translation() {
        let mut scene = Scene::default();
        scene.model.translation = [1.0, 2.0, 3.0];
        scene.model.rotation_deg = [0.0, 0.0, 90.0];
        scene.model.scale = 2.0;
        let m = world_from_unit(&scene, [1.0, 0.5, 0.25]);
        // u = +x corner maps to 2 * (1, 0, 0) rotated 90 deg about Z = (0, 2, 0), then + T.
        let p = m.transform_point3(DVec3::X);
        assert!((p - DVec3::new(1.0, 4.0, 3.0)).length() < 1e-12);
    }

    #[test]
    fn jitter_is_in_unit_interval() {
        for py in 0..64 {
            for px in 0..64 {
                let j = jitter(px, py);
                assert!((0.0..1.0).contains(&j));
            }
        }
    }
}
