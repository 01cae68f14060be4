#!/bin/sh
# Regenerates clients/learner/samples/reach: the eight reach demonstrations
# and the calibration pairs (the ignored test write_the_sample_files in
# clients/learner/tests/learner/lift_reach_files.rs, from lift::reach's synthetic
# reaches and simulated scene), then the calibration fitted to those pairs
# by `apprentice calibrate`. Deterministic: rerunning it reproduces the
# committed files (the test the_sample_files_are_what_the_generator_writes
# checks they are current).
set -eu
cd "$(dirname "$0")/.."
cargo test -p apprentice-learner --test learner -- --ignored --exact lift_reach_files::write_the_sample_files
cargo build -p apprentice-cli
./target/debug/apprentice calibrate clients/learner/samples/reach/calibration/pairs.csv \
    --out clients/learner/samples/reach/calibration/calibration.toml
