#!/usr/bin/env bash
# Your own robot's logs, end to end: ROS1 bags, ROS2 bag folders or MCAP files with your own
# topics and standard messages (no vslearn metadata needed).
# Usage: examples/your_own_bag.sh BAGS_DIR CAMERA_TOPIC CMD_TOPIC REWARD_TOPIC [OUT_DIR]
#   e.g. examples/your_own_bag.sh bags/ /camera/image_raw/compressed /cmd_vel /reward out
set -euo pipefail
bags=$1 camera=$2 cmd=$3 reward=$4 out=${5:-own_robot}

# what the logs hold: one line per file, then one file's topics with their types
vslearn info "$bags"
vslearn info "$(find "$bags" -maxdepth 1 \( -name '*.bag' -o -name '*.mcap' \) | head -1)"
# image features of the camera (name its observer), the commands (Twist: linear.x, angular.z,
# zero-order hold onto the frames) and the reward topic, into one feature table
vslearn extract "$bags" --out "$out/features.parquet" --camera-topic "$camera=robot" \
    --command-topic "$cmd" --reward-topic "$reward"
# one CVA model per target the camera sees, inputs = the command columns
vslearn identify "$out/features.parquet" --out "$out/models"
# Q-learning on the models' states from the logged transitions, actions = k-means of the
# logged commands (--actions 5), reward = the reward column
vslearn train --models "$out/models" --role robot --env log --data "$out/features.parquet" \
    --out "$out/policy" --bins 5
# what the policy would have done on every frame, beside the logged command
vslearn act "$out/features.parquet" --policy "$out/policy" --out "$out/act.parquet"
