//! The experiment files shipped in configs/experiments/ are valid and name what they say.

use std::path::Path;

use huge_config::RunConfig;
use huge_experiment::Grid;

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

#[test]
fn d10_is_six_benchmarks_three_methods_and_four_seeds_at_the_configs_own_budgets() {
    let grid = Grid::load(&repo().join("configs/experiments/d10.toml"), None).unwrap();
    let names: Vec<&str> = grid.benchmarks.iter().map(|b| b.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "four_rooms",
            "maze",
            "pusher",
            "kitchen",
            "block_stacking",
            "bandu"
        ]
    );
    assert_eq!(grid.methods, ["huge", "gcsl", "oracle"]);
    assert_eq!(grid.seeds, [100, 101, 102, 103]);
    assert_eq!(grid.cells.len(), 6 * 3 * 4);
    for cell in &grid.cells {
        let own = RunConfig::load(&cell.config, &[]).unwrap();
        assert_eq!(cell.budget, own.run.timesteps, "{}", cell.id());
        // The table is the distance at the end of the budget.
        let config = RunConfig::load(&cell.config, &cell.overrides).unwrap();
        assert!(!config.run.stop_on_success, "{}", cell.id());
        assert_eq!(config.run.algorithm.name(), cell.method, "{}", cell.id());
        assert!(cell.lockstep);
    }
}

#[test]
fn smoke_is_four_small_four_rooms_cells() {
    let grid = Grid::load(&repo().join("configs/experiments/smoke.toml"), None).unwrap();
    let ids: Vec<String> = grid.cells.iter().map(|c| c.id()).collect();
    assert_eq!(
        ids,
        [
            "four_rooms/huge/s0",
            "four_rooms/huge/s1",
            "four_rooms/gcsl/s0",
            "four_rooms/gcsl/s1"
        ]
    );
    for cell in &grid.cells {
        let config = RunConfig::load(&cell.config, &cell.overrides).unwrap();
        assert_eq!(config.run.timesteps, 3000);
        assert_eq!(config.learner.hidden, [64, 64]);
        assert_eq!(config.selector.hidden, [64, 64]);
        assert_eq!(config.run.algorithm.name(), cell.method);
        assert!(cell.lockstep);
    }
}
