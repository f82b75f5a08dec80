//! Environments by Gymnasium id.

use super::ant::Ant;
use super::half_cheetah::HalfCheetah;
use super::hopper::Hopper;
use super::humanoid::Humanoid;
use super::inverted_double_pendulum::InvertedDoublePendulum;
use super::inverted_pendulum::InvertedPendulum;
use super::mujoco_env::MujocoEnv;
use super::walker2d::Walker2d;
use super::{Env, EnvError, EnvOptions};

/// Every environment id dembpo provides.
pub const ENV_IDS: [&str; 7] = [
    "Hopper-v5",
    "Walker2d-v5",
    "HalfCheetah-v5",
    "Ant-v5",
    "Humanoid-v5",
    "InvertedPendulum-v5",
    "InvertedDoublePendulum-v5",
];

/// Creates an environment with Gymnasium's default constructor arguments.
pub fn make_env(id: &str) -> Result<Box<dyn Env>, EnvError> {
    make_env_with(id, &EnvOptions::default())
}

/// Creates an environment with the given observation options. Options an environment does not
/// have must stay at their defaults.
pub fn make_env_with(id: &str, opts: &EnvOptions) -> Result<Box<dyn Env>, EnvError> {
    let id = canonical_id(id)?;
    let defaults = EnvOptions::default();
    let reject =
        |env: &'static str, option: &'static str| Err(EnvError::UnsupportedOption { env, option });
    let cfrc_changed =
        opts.include_cfrc_ext_in_observation != defaults.include_cfrc_ext_in_observation;
    let humanoid_only_changed = opts.include_cinert_in_observation
        != defaults.include_cinert_in_observation
        || opts.include_cvel_in_observation != defaults.include_cvel_in_observation
        || opts.include_qfrc_actuator_in_observation
            != defaults.include_qfrc_actuator_in_observation;
    if id != "Humanoid-v5" && humanoid_only_changed {
        return reject(id, "include_cinert/cvel/qfrc_actuator_in_observation");
    }
    if !matches!(id, "Ant-v5" | "Humanoid-v5") && cfrc_changed {
        return reject(id, "include_cfrc_ext_in_observation");
    }
    Ok(match id {
        "Hopper-v5" => Box::new(MujocoEnv::new(Hopper)?),
        "Walker2d-v5" => Box::new(MujocoEnv::new(Walker2d)?),
        "HalfCheetah-v5" => Box::new(MujocoEnv::new(HalfCheetah)?),
        "Ant-v5" => Box::new(MujocoEnv::new(Ant {
            include_cfrc_ext: opts.include_cfrc_ext_in_observation,
        })?),
        "Humanoid-v5" => Box::new(MujocoEnv::new(Humanoid {
            include_cinert: opts.include_cinert_in_observation,
            include_cvel: opts.include_cvel_in_observation,
            include_qfrc_actuator: opts.include_qfrc_actuator_in_observation,
            include_cfrc_ext: opts.include_cfrc_ext_in_observation,
        })?),
        "InvertedPendulum-v5" => Box::new(MujocoEnv::new(InvertedPendulum)?),
        "InvertedDoublePendulum-v5" => Box::new(MujocoEnv::new(InvertedDoublePendulum)?),
        _ => unreachable!("canonical_id returns one of ENV_IDS"),
    })
}

/// Maps `id` to its entry in [`ENV_IDS`], or an error naming the closest id and listing all.
pub fn canonical_id(id: &str) -> Result<&'static str, EnvError> {
    if let Some(found) = ENV_IDS.iter().find(|known| **known == id) {
        return Ok(found);
    }
    let suggestion = crate::util::suggest(id, &ENV_IDS)
        .map(|s| format!(" (did you mean '{s}'?)"))
        .unwrap_or_default();
    Err(EnvError::UnknownId {
        id: id.to_string(),
        suggestion,
        valid: ENV_IDS.join(", "),
    })
}

/// One row of `dembpo env list`.
#[derive(Debug, Clone)]
pub struct EnvInfo {
    pub id: &'static str,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub action_low: f64,
    pub action_high: f64,
}

pub fn env_info(id: &str) -> Result<EnvInfo, EnvError> {
    let env = make_env(id)?;
    let s = env.spec();
    let low = s.action_low.iter().copied().fold(f64::INFINITY, f64::min);
    let high = s
        .action_high
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    Ok(EnvInfo {
        id: s.id,
        obs_dim: s.obs_dim,
        act_dim: s.act_dim,
        action_low: low,
        action_high: high,
    })
}

pub fn list_envs() -> Result<Vec<EnvInfo>, EnvError> {
    ENV_IDS.iter().map(|id| env_info(id)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_id_suggests_and_lists() {
        let err = make_env("hopper-v5").err().unwrap().to_string();
        assert_eq!(
            err,
            "unknown environment 'hopper-v5' (did you mean 'Hopper-v5'?); valid ids: Hopper-v5, Walker2d-v5, \
             HalfCheetah-v5, Ant-v5, Humanoid-v5, InvertedPendulum-v5, InvertedDoublePendulum-v5"
        );
        let err = make_env("CartPole-v1").err().unwrap().to_string();
        assert!(
            err.starts_with("unknown environment 'CartPole-v1'; valid ids: Hopper-v5"),
            "{err}"
        );
    }

    #[test]
    fn dimensions_match_gymnasium() {
        let want = [
            ("Hopper-v5", 11, 3),
            ("Walker2d-v5", 17, 6),
            ("HalfCheetah-v5", 17, 6),
            ("Ant-v5", 105, 8),
            ("Humanoid-v5", 348, 17),
            ("InvertedPendulum-v5", 4, 1),
            ("InvertedDoublePendulum-v5", 9, 1),
        ];
        for (id, obs, act) in want {
            let info = env_info(id).unwrap();
            assert_eq!((info.obs_dim, info.act_dim), (obs, act), "{id}");
        }
        assert_eq!(env_info("InvertedPendulum-v5").unwrap().action_high, 3.0);
        assert_eq!(env_info("Humanoid-v5").unwrap().action_low, -0.4);
    }

    #[test]
    fn mbpo_truncated_observations() {
        for (id, dim) in [("Ant-v5", 27), ("Humanoid-v5", 45), ("Hopper-v5", 11)] {
            assert_eq!(
                make_env_with(id, &EnvOptions::mbpo_truncated(id))
                    .unwrap()
                    .spec()
                    .obs_dim,
                dim,
                "{id}"
            );
        }
        let humanoid = EnvOptions::mbpo_truncated("Humanoid-v5");
        let err = make_env_with("Hopper-v5", &humanoid)
            .err()
            .unwrap()
            .to_string();
        assert_eq!(
            err,
            "option include_cinert/cvel/qfrc_actuator_in_observation is not supported by Hopper-v5"
        );
        let only_cfrc = EnvOptions {
            include_cfrc_ext_in_observation: false,
            ..Default::default()
        };
        let err = make_env_with("Walker2d-v5", &only_cfrc)
            .err()
            .unwrap()
            .to_string();
        assert_eq!(
            err,
            "option include_cfrc_ext_in_observation is not supported by Walker2d-v5"
        );
    }
}
