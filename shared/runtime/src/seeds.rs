//! Seeds of the roles' random streams, derived from the run's seed so that no two roles, and
//! no two incarnations of one role, share a stream. Both drivers use the same derivation.

/// Whose stream a seed is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeedRole {
    Learner,
    Selector,
    /// Rollout worker `index`.
    Rollout(u32),
    /// The run's own synthetic labeller.
    Labeller,
    /// A synthetic labeller a person attached by name (`huge label --run DIR --name NAME`).
    AttachedLabeller(u64),
}

impl SeedRole {
    fn number(self) -> u64 {
        match self {
            SeedRole::Learner => 1,
            SeedRole::Selector => 2,
            SeedRole::Rollout(i) => 3 + 100 * i as u64,
            SeedRole::Labeller => 4,
            SeedRole::AttachedLabeller(name_hash) => 5 ^ (name_hash << 16),
        }
    }
}

/// The seed of `role`'s `incarnation` (0 for the first process, +1 per restart).
pub fn role_seed(run_seed: u64, role: SeedRole, incarnation: u64) -> u64 {
    run_seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(role.number())
        .wrapping_add(incarnation << 32)
}

/// A stable hash of an attached labeller's name, for [`SeedRole::AttachedLabeller`].
pub fn name_hash(name: &str) -> u64 {
    name.bytes()
        .fold(0u64, |h, b| h.wrapping_mul(31).wrapping_add(b as u64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roles_and_incarnations_get_different_seeds() {
        let seeds = [
            role_seed(7, SeedRole::Learner, 0),
            role_seed(7, SeedRole::Learner, 1),
            role_seed(7, SeedRole::Selector, 0),
            role_seed(7, SeedRole::Rollout(0), 0),
            role_seed(7, SeedRole::Rollout(1), 0),
            role_seed(7, SeedRole::Labeller, 0),
            role_seed(7, SeedRole::AttachedLabeller(name_hash("bot")), 0),
        ];
        for (i, a) in seeds.iter().enumerate() {
            for b in &seeds[i + 1..] {
                assert_ne!(a, b);
            }
        }
    }
}
