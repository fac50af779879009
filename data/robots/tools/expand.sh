#!/usr/bin/env bash
# Reproduce the xacro expansions in this folder (run from /work/scratch/urdf).
# Needs: python venv with PyPI `xacro==2.1.1` (+PyYAML) at .venv, the mirrored repos under /work/.mirror,
# and tools/shim (a 10-line stand-in for ament_index_python so $(find pkg) resolves to /tmp/pkgs/pkg).
set -euo pipefail
M=/work/.mirror
rm -rf /tmp/pkgs && mkdir -p /tmp/pkgs/{ur_description,franka_description,kuka_kr6_support,kuka_resources}
git --git-dir=$M/UniversalRobots+Universal_Robots_ROS2_Description/repo archive 2221ec0f720fb1af99339eb891639b499b62f1da urdf config package.xml | tar -x -C /tmp/pkgs/ur_description
git --git-dir=$M/frankaemika+franka_ros/repo archive c11f000c2737acc22ed8dfeff40555b2644a4294:franka_description robots package.xml | tar -x -C /tmp/pkgs/franka_description
git --git-dir=$M/ros-industrial+kuka_experimental/repo archive e78bbd15edb2b39c9053ff3b963ef2947e10a531:kuka_kr6_support urdf package.xml | tar -x -C /tmp/pkgs/kuka_kr6_support
git --git-dir=$M/ros-industrial+kuka_experimental/repo archive e78bbd15edb2b39c9053ff3b963ef2947e10a531:kuka_resources urdf package.xml | tar -x -C /tmp/pkgs/kuka_resources
X="env PYTHONPATH=tools/shim .venv/bin/xacro"
for t in ur5 ur10 ur3; do $X /tmp/pkgs/ur_description/urdf/ur.urdf.xacro ur_type:=$t name:=$t > $t/$t.urdf; done
$X /tmp/pkgs/franka_description/robots/panda/panda.urdf.xacro gazebo:=true hand:=false arm_id:=panda > panda/panda.urdf
$X /tmp/pkgs/kuka_kr6_support/urdf/kr6r900sixx.xacro > kr6/kr6r900sixx.urdf
sed -i 's#/tmp/pkgs/#(pkg)/#' ur5/ur5.urdf ur10/ur10.urdf ur3/ur3.urdf panda/panda.urdf kr6/kr6r900sixx.urdf
git --git-dir=$M/RobotLocomotion+models/repo show 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb:iiwa_description/urdf/iiwa14_no_collision.urdf > iiwa14/iiwa14_no_collision.urdf
python3 tools/make_nasty.py
