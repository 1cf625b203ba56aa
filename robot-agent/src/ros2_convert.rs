//! Pure conversions between the base's ROS 2 messages and the loop's
//! measurements, with the conventions they carry:
//!
//! * `/odom`: the twist in `child_frame_id` (the body, REP-105) stands in
//!   for the encoders: `linear.x` is v, `angular.z` is ω (REP-103, counter-
//!   clockwise positive).
//! * `/imu/data`: `angular_velocity.z` is the yaw rate. The orientation is
//!   used only when the IMU estimates it: REP-145 marks a quantity that is
//!   not estimated with −1 in element 0 of its covariance. An IMU without a
//!   yaw rate (angular-velocity covariance −1) is of no use to the EKF.
//!   The IMU is taken as mounted z-up and aligned with `base_link`.
//! * `/fix`: `status.status` −1 no fix, 0 single, 1 SBAS (as GGA's DGPS, 2),
//!   2 GBAS, which RTK receivers report for an RTK fix (GGA 4). The
//!   horizontal σ is the larger of the east and north variances' roots,
//!   used when the covariance type is not unknown (0).
//!
//! Every number must be finite; a message that is not is rejected, named.

use crate::geometry::Twist;
use crate::ros2_msgs as msgs;
use crate::sensors::gnss::GnssObservation;
use crate::sensors::imu::ImuSample;

/// Why a message was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Rejected {
    #[error("{0} is not a finite number")]
    NotFinite(&'static str),
    #[error("the IMU does not report angular velocity (its covariance[0] is -1)")]
    NoYawRate,
    #[error("the battery percentage is outside 0 to 1")]
    Percentage,
}

fn finite(what: &'static str, v: f64) -> Result<f64, Rejected> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Rejected::NotFinite(what))
    }
}

/// The body twist of a base's `nav_msgs/Odometry`.
pub fn odometry_twist(m: &msgs::Odometry) -> Result<Twist, Rejected> {
    let t = &m.twist.twist;
    Ok(Twist::new(finite("twist.linear.x", t.linear.x)?, finite("twist.angular.z", t.angular.z)?))
}

/// The yaw rate and, when estimated, the yaw of a `sensor_msgs/Imu`.
pub fn imu_sample(m: &msgs::Imu) -> Result<ImuSample, Rejected> {
    if m.angular_velocity_covariance[0] == -1.0 {
        return Err(Rejected::NoYawRate);
    }
    let yaw_rate = finite("angular_velocity.z", m.angular_velocity.z)?;
    let q = &m.orientation;
    let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    let yaw = (m.orientation_covariance[0] != -1.0 && norm.is_finite() && (norm - 1.0).abs() < 0.1).then(|| q.yaw());
    Ok(ImuSample { yaw_rate, yaw })
}

/// The GGA fix quality of a `NavSatStatus`.
pub fn fix_quality(status: i8) -> u8 {
    match status {
        2 => 4,
        1 => 2,
        0 => 1,
        _ => 0,
    }
}

/// A `sensor_msgs/NavSatFix` as a GNSS observation.
/// The battery's reading: NaN (unknown) quantities become none; a
/// percentage outside 0..1 is refused.
pub fn battery(m: &msgs::BatteryState) -> Result<crate::health::Battery, Rejected> {
    let known = |x: f32| (x.is_finite()).then_some(x as f64);
    let percentage = known(m.percentage).or_else(|| (m.capacity > 0.0).then(|| m.charge / m.capacity).and_then(known));
    if percentage.is_some_and(|p| !(0.0..=1.0).contains(&p)) {
        return Err(Rejected::Percentage);
    }
    Ok(crate::health::Battery {
        percentage,
        voltage: known(m.voltage),
        current: known(m.current),
        charging: m.power_supply_status == msgs::POWER_SUPPLY_STATUS_CHARGING,
    })
}

pub fn navsat_observation(m: &msgs::NavSatFix) -> Result<GnssObservation, Rejected> {
    let quality = fix_quality(m.status.status);
    if quality == 0 {
        return Ok(GnssObservation::Geodetic { lat: f64::NAN, lon: f64::NAN, quality: 0, sigma: None });
    }
    let lat = finite("latitude", m.latitude)?;
    let lon = finite("longitude", m.longitude)?;
    let c = &m.position_covariance;
    let sigma = (m.position_covariance_type != 0).then(|| c[0].max(c[4]).sqrt()).filter(|s| s.is_finite() && *s > 0.0);
    Ok(GnssObservation::Geodetic { lat, lon, quality, sigma })
}

/// The command as `geometry_msgs/Twist`.
pub fn twist_msg(cmd: Twist) -> msgs::Twist {
    msgs::Twist { linear: msgs::Vector3 { x: cmd.v, ..Default::default() }, angular: msgs::Vector3 { z: cmd.omega, ..Default::default() } }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn imu(cov0: f64, q: msgs::Quaternion, rate: f64) -> msgs::Imu {
        msgs::Imu {
            header: msgs::Header::default(),
            orientation: q,
            orientation_covariance: [cov0, 0.0, 0.0, 0.0, cov0.max(0.0), 0.0, 0.0, 0.0, cov0.max(0.0)],
            angular_velocity: msgs::Vector3 { z: rate, ..Default::default() },
            angular_velocity_covariance: [1e-6, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 1e-6],
            linear_acceleration: msgs::Vector3::default(),
            linear_acceleration_covariance: [0.0; 9],
        }
    }

    #[test]
    fn rep145_orientation_is_used_only_when_estimated() {
        let q = msgs::Quaternion::from_yaw(1.2);
        let s = imu_sample(&imu(1e-4, q, 0.3)).unwrap();
        assert_eq!(s.yaw_rate, 0.3);
        assert!((s.yaw.unwrap() - 1.2).abs() < 1e-12);
        assert_eq!(imu_sample(&imu(-1.0, q, 0.3)).unwrap().yaw, None, "covariance[0] = -1: no orientation");
        let zero = msgs::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 0.0 };
        assert_eq!(imu_sample(&imu(0.0, zero, 0.3)).unwrap().yaw, None, "an all-zero quaternion is no orientation");
        let mut m = imu(0.0, q, 0.3);
        m.angular_velocity_covariance[0] = -1.0;
        assert_eq!(imu_sample(&m), Err(Rejected::NoYawRate));
        assert_eq!(imu_sample(&imu(0.0, q, f64::NAN)), Err(Rejected::NotFinite("angular_velocity.z")));
    }

    #[test]
    fn navsat_status_maps_to_gga_quality_and_known_covariance_is_used() {
        let mut m = msgs::NavSatFix {
            header: msgs::Header::default(),
            status: msgs::NavSatStatus { status: 2, service: 1 },
            latitude: 42.858,
            longitude: -80.266,
            altitude: 215.0,
            position_covariance: [1e-4, 0.0, 0.0, 0.0, 4e-4, 0.0, 0.0, 0.0, 1e-3],
            position_covariance_type: 2,
        };
        assert_eq!(navsat_observation(&m).unwrap(), GnssObservation::Geodetic { lat: 42.858, lon: -80.266, quality: 4, sigma: Some(0.02) });
        m.position_covariance_type = 0;
        assert!(matches!(navsat_observation(&m).unwrap(), GnssObservation::Geodetic { sigma: None, .. }));
        for (status, q) in [(-1, 0), (0, 1), (1, 2), (2, 4)] {
            assert_eq!(fix_quality(status), q);
        }
        m.status.status = -1;
        m.latitude = f64::NAN;
        assert!(matches!(navsat_observation(&m).unwrap(), GnssObservation::Geodetic { quality: 0, .. }), "no fix: NaN positions are expected");
        m.status.status = 2;
        assert_eq!(navsat_observation(&m), Err(Rejected::NotFinite("latitude")));
    }

    proptest! {
        /// Whatever a base sends, a conversion either refuses it, named, or
        /// yields finite numbers.
        #[test]
        fn conversions_never_pass_on_a_non_finite_number(v in prop::num::f64::ANY, w in prop::num::f64::ANY, qz in prop::num::f64::ANY, qw in prop::num::f64::ANY) {
            let mut o = msgs::Odometry {
                header: msgs::Header::default(),
                child_frame_id: "base_link".into(),
                pose: msgs::PoseWithCovariance { pose: msgs::Pose::default(), covariance: msgs::Covariance6::default() },
                twist: msgs::TwistWithCovariance { twist: msgs::Twist::default(), covariance: msgs::Covariance6::default() },
            };
            o.twist.twist.linear.x = v;
            o.twist.twist.angular.z = w;
            if let Ok(t) = odometry_twist(&o) {
                prop_assert!(t.v.is_finite() && t.omega.is_finite());
            }
            let m = imu(0.0, msgs::Quaternion { x: 0.0, y: 0.0, z: qz, w: qw }, w);
            if let Ok(s) = imu_sample(&m) {
                prop_assert!(s.yaw_rate.is_finite() && s.yaw.is_none_or(f64::is_finite));
            }
        }
    }
}
