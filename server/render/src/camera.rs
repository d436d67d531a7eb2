//! The pinhole camera of a render: where it is, what it looks at, its vertical field of view.

use rigstream_anim::glam::{self, Mat4, Vec3};

use crate::RenderError;

/// A perspective camera (right-handed, +y up, like glTF).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Eye position (scene units).
    pub position: Vec3,
    /// The point it looks at.
    pub target: Vec3,
    /// Vertical field of view in degrees (1..=170).
    pub fov_y_deg: f32,
}

impl Camera {
    /// Checks the camera is drawable: finite, eye ≠ target, fov in range.
    ///
    /// # Errors
    /// [`RenderError::BadRequest`] naming the field.
    pub fn validate(&self) -> Result<(), RenderError> {
        if !(self.position.is_finite() && self.target.is_finite()) {
            return Err(RenderError::BadRequest(
                "camera position and target must be finite".into(),
            ));
        }
        if self.position.distance(self.target) < 1e-6 {
            return Err(RenderError::BadRequest(
                "camera position and target are the same point".into(),
            ));
        }
        if !(1.0..=170.0).contains(&self.fov_y_deg) {
            return Err(RenderError::BadRequest(format!(
                "camera fov_y_deg {} must be 1..=170",
                self.fov_y_deg
            )));
        }
        Ok(())
    }

    /// A camera that frames a sphere (centre, radius) from the front right (+z, +x), a little
    /// above.
    pub fn framing(center: Vec3, radius: f32) -> Self {
        let radius = radius.max(1e-3);
        let fov: f32 = 40.0;
        let distance = radius / (fov.to_radians() * 0.5).sin() * 1.05;
        let dir = Vec3::new(0.45, 0.3, 1.0).normalize();
        Self {
            position: center + dir * distance,
            target: center,
            fov_y_deg: fov,
        }
    }

    /// The view matrix.
    pub fn view(&self) -> Mat4 {
        let forward = (self.target - self.position).normalize_or_zero();
        let up = if forward.cross(Vec3::Y).length_squared() < 1e-8 {
            Vec3::Z
        } else {
            Vec3::Y
        };
        glam::camera::rh::view::look_at_mat4(self.position, self.target, up)
    }

    /// Projection × view for an image of `aspect` (width / height); depth 0..1, near and
    /// far planes from the distance to the target.
    pub fn view_proj(&self, aspect: f32) -> Mat4 {
        let d = self.position.distance(self.target).max(1e-3);
        let proj = glam::camera::rh::proj::directx::perspective(
            self.fov_y_deg.to_radians(),
            aspect,
            d * 0.01,
            d * 100.0,
        );
        proj * self.view()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_target_projects_to_the_centre_and_bad_cameras_are_refused() {
        let c = Camera {
            position: Vec3::new(1.0, 2.0, 3.0),
            target: Vec3::new(0.0, 1.0, 0.0),
            fov_y_deg: 45.0,
        };
        let p = c.view_proj(1.5).project_point3(c.target);
        assert!(p.x.abs() < 1e-5 && p.y.abs() < 1e-5 && (0.0..1.0).contains(&p.z));
        let mut bad = c;
        bad.target = bad.position;
        assert!(bad.validate().is_err());
        bad = c;
        bad.fov_y_deg = 0.0;
        assert!(bad.validate().is_err());
        bad = c;
        bad.position.x = f32::NAN;
        assert!(bad.validate().is_err());
        // Straight down still has an up vector.
        let down = Camera {
            position: Vec3::new(0.0, 5.0, 0.0),
            target: Vec3::ZERO,
            fov_y_deg: 45.0,
        };
        assert!(down.view_proj(1.0).is_finite());
    }
}
