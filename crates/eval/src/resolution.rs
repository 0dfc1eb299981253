//! The resolution ratio ρ of SPEC §5 (`get_carterian_res`): how much coarser the radar's
//! Cartesian resolution is than the LiDAR's at a point. RNE divides the end-point error by ρ
//! so that a radar method is not charged for errors below what the sensor can resolve.

/// Sensor resolution (Δr (m), Δθ elevation (rad), Δφ azimuth (rad)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resolution {
    pub range: f64,
    pub elevation: f64,
    pub azimuth: f64,
}

const DEG: f64 = std::f64::consts::PI / 180.0;

/// The VoD radar (ZF FRGen21): 0.2 m, 1.5° elevation, 1.5° azimuth.
pub const RADAR_RES: Resolution = Resolution {
    range: 0.2,
    elevation: 1.5 * DEG,
    azimuth: 1.5 * DEG,
};

/// The Velodyne HDL-64E: 0.04 m, 0.4° elevation, 0.08° azimuth.
pub const LIDAR_RES: Resolution = Resolution {
    range: 0.04,
    elevation: 0.4 * DEG,
    azimuth: 0.08 * DEG,
};

/// `sqrt(x_res + y_res + z_res)` of SPEC §5: each axis's resolution is the sum of
/// `|∂axis/∂(r, θ, φ)| · Δ`, and the three are summed before the square root (the official
/// formula, not an L2 norm; SPEC §9 item 11). At the origin θ and φ are taken as 0, which
/// keeps the value finite (`sqrt(Δr)`).
pub fn cartesian_resolution(p: [f64; 3], res: Resolution) -> f64 {
    let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    let theta = if r > 0.0 {
        (p[2] / r).clamp(-1.0, 1.0).asin()
    } else {
        0.0
    };
    let phi = p[1].atan2(p[0]);
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    let x = (cp * ct).abs() * res.range + (r * st * cp).abs() * res.elevation + (r * ct * sp).abs() * res.azimuth;
    let y = (sp * ct).abs() * res.range + (r * sp * st).abs() * res.elevation + (r * ct * cp).abs() * res.azimuth;
    let z = st.abs() * res.range + (r * ct).abs() * res.elevation;
    (x + y + z).sqrt()
}

/// ρ = res_radar / res_lidar at a point given in radar coordinates (the pc1 point).
pub fn resolution_ratio(p: [f64; 3]) -> f64 {
    cartesian_resolution(p, RADAR_RES) / cartesian_resolution(p, LIDAR_RES)
}

/// ρ of an `f32` point, the form the metrics use.
pub(crate) fn rho_f32(p: &[f32; 3]) -> f64 {
    resolution_ratio(p.map(f64::from))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_the_x_axis_the_formula_reduces_by_hand() {
        // On the x axis at 10 m: θ = φ = 0, so x = Δr, y = r·Δφ, z = r·Δθ.
        let radar = (0.2 + 10.0 * 1.5 * DEG + 10.0 * 1.5 * DEG).sqrt();
        let lidar = (0.04 + 10.0 * 0.08 * DEG + 10.0 * 0.4 * DEG).sqrt();
        assert!((resolution_ratio([10.0, 0.0, 0.0]) - radar / lidar).abs() < 1e-12);
        assert!((cartesian_resolution([10.0, 0.0, 0.0], RADAR_RES) - radar).abs() < 1e-12);
    }

    #[test]
    fn sum_not_l2_norm() {
        // At 45° azimuth the x and y terms are equal; an L2 norm would give a different value.
        let p = [20.0, 20.0, 0.0];
        let r = (800.0f64).sqrt();
        let c = std::f64::consts::FRAC_1_SQRT_2;
        let axis = c * 0.2 + r * c * 1.5 * DEG;
        let expected = (2.0 * axis + r * 1.5 * DEG).sqrt();
        assert!((cartesian_resolution(p, RADAR_RES) - expected).abs() < 1e-12);
    }

    #[test]
    fn origin_is_finite() {
        let rho = resolution_ratio([0.0, 0.0, 0.0]);
        assert!((rho - (0.2f64 / 0.04).sqrt()).abs() < 1e-12);
    }
}
