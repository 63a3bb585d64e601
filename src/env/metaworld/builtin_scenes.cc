// The built-in scenes, written for this project. Names, joint placements, inertias, contact
// parameters and start poses follow MetaWorld's Sawyer scenes (measured from the compiled
// models; MetaWorld is MIT-licensed, see shared/metaworld/LICENSE-metaworld); meshes are
// replaced by boxes, capsules and spheres, textures by builtin ones.
// The robot is invisible, as in ERL-VLM's images, so it has collision geometry only.
#include "builtin_scenes.h"

namespace erlvlm::env::metaworld {
namespace {

const char* kHeader = R"(<mujoco model="erlvlm-sawyer">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.0025" iterations="50" tolerance="1e-10" solver="Newton" jacobian="dense" cone="elliptic"/>
  <visual>
    <map znear="0.01" fogstart="1.5" fogend="5"/>
    <quality shadowsize="4096" offsamples="4"/>
    <headlight ambient="0.4 0.4 0.4"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.5 0.495 0.48" rgb2="0.5 0.495 0.48" width="32" height="32"/>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1="0.35 0.35 0.37" rgb2="0.3 0.3 0.32" width="256" height="256"/>
    <texture name="wood_tex" type="cube" builtin="flat" rgb1="0.5 0.36 0.25" rgb2="0.45 0.32 0.22" mark="random" random="0.04" markrgb="0.4 0.28 0.19" width="128" height="128"/>
    <material name="floor" texture="floor_tex" texrepeat="12 12" shininess="0.3" specular="0.5" reflectance="0.2"/>
    <material name="wood" texture="wood_tex" shininess="0.3" specular="0.5"/>
    <material name="metal" rgba="0.6 0.62 0.65 1" shininess="1" specular="0.5" reflectance="0.3"/>
    <material name="invisible" rgba="0.3 0.3 1 0"/>
  </asset>
  <default>
    <joint limited="true" armature="0.001" damping="10"/>
    <geom contype="0" conaffinity="0"/>
    <site rgba="0.5 0.5 0.5 1" size="0.01"/>
    <default class="collider">
      <geom contype="1" conaffinity="1" group="4" material="invisible"/>
    </default>
    <default class="finger">
      <geom type="box" size="0.045 0.003 0.015" contype="1" conaffinity="1" condim="4" margin="0.001" rgba="1 1 1 0"/>
    </default>
    <default class="fixture">
      <geom type="box" conaffinity="1" condim="3"/>
    </default>
    <default class="part">
      <geom type="box" contype="1" conaffinity="1" condim="3" solimp="0.99 0.99 0.01" solref="0.01 1"/>
    </default>
  </default>
  <worldbody>
    <light directional="true" castshadow="false" diffuse="0.3 0.3 0.3" specular="0.3 0.3 0.3" pos="-1 -1 1" dir="1 1 -1"/>
    <light directional="true" diffuse="0.3 0.3 0.3" specular="0.3 0.3 0.3" pos="1 -1 1" dir="-1 1 -1"/>
    <light directional="true" castshadow="false" diffuse="0.3 0.3 0.3" specular="0.3 0.3 0.3" pos="0 1 1" dir="0 -1 -1"/>
    <camera name="topview" pos="0 0.5 1.5"/>
    <camera name="sweep-into-v2" fovy="50" pos="-0.3 0.8 0.45" quat="0.675794 -0.208881 -0.209048 0.675256"/>
    <camera name="drawer-open-v2" fovy="60" pos="0 0.5 0.5" quat="0.968912 0.247404 0 0"/>
    <camera name="soccer-v2" fovy="55" pos="0.2 0.55 0.4" quat="-0.312783 0.129596 -0.315964 0.886306"/>
    <geom name="floor" type="plane" size="4 4 0.1" pos="0 0 -0.913" material="floor" contype="1" conaffinity="1" condim="3"/>
)";

// Sawyer arm, gripper and the mocap target, with MetaWorld's kinematic chain and inertias.
const char* kRobot = R"(
    <body name="base">
      <site name="basesite"/>
      <body name="right_arm_base_link">
        <body name="right_l0" pos="0 0 0.08">
          <inertial pos="0.024366 0.010969 0.14363" quat="0.894823 0.00899958 -0.170275 0.412573" mass="5.3213" diaginertia="0.0651588 0.0510944 0.0186218"/>
          <joint name="right_j0" axis="0 0 1" range="-3.0503 3.0503"/>
          <body name="head" pos="0 0 0.2965">
            <inertial pos="0.0053207 0 0.1021" mass="1.5795" diaginertia="0.0118334 0.00827089 0.00496574"/>
            <body name="head_camera" pos="0.0228027 0 0.216572" quat="0.342813 -0.618449 0.618449 -0.342813">
              <site name="headsite"/>
            </body>
          </body>
          <body name="right_l1" pos="0.081 0.05 0.237" quat="0.5 -0.5 0.5 0.5">
            <inertial pos="-0.0030849 -0.026811 0.092521" quat="0.424888 0.891987 0.132364 -0.0794296" mass="4.505" diaginertia="0.0224339 0.0221624 0.0097097"/>
            <joint name="right_j1" axis="0 0 1" range="-3.8 -0.5"/>
            <body name="right_l2" pos="0 -0.14 0.1425" quat="0.707107 0.707107 0 0">
              <inertial pos="-0.00016044 -0.014967 0.13582" quat="0.707831 -0.0524761 0.0516007 0.702537" mass="1.745" diaginertia="0.0257928 0.025506 0.00292515"/>
              <joint name="right_j2" axis="0 0 1" range="-3.0426 3.0426"/>
              <body name="right_l3" pos="0 -0.042 0.26" quat="0.707107 -0.707107 0 0">
                <inertial pos="-0.0048135 -0.0281 -0.084154" quat="0.902999 0.385391 -0.0880901 0.168247" mass="2.5097" diaginertia="0.0102404 0.0096997 0.00369622"/>
                <joint name="right_j3" axis="0 0 1" range="-3.0439 3.0439"/>
                <site name="armsite"/>
                <body name="right_l4" pos="0 -0.125 -0.1265" quat="0.707107 0.707107 0 0">
                  <inertial pos="-0.0018844 0.0069001 0.1341" quat="0.803612 0.031257 -0.0298334 0.593582" mass="1.1136" diaginertia="0.0136549 0.0135493 0.00127353"/>
                  <joint name="right_j4" axis="0 0 1" range="-2.9761 2.9761"/>
                  <body name="right_l5" pos="0 0.031 0.275" quat="0.707107 -0.707107 0 0">
                    <inertial pos="0.0061133 -0.023697 0.076416" quat="0.404076 0.9135 0.0473125 0.00158335" mass="1.5625" diaginertia="0.00474131 0.00422857 0.00190672"/>
                    <joint name="right_j5" axis="0 0 1" range="-2.9761 2.9761"/>
                    <body name="right_l6" pos="0 -0.11 0.1053" quat="0.0616248 0.06163 -0.704416 0.704416">
                      <inertial pos="0 0.0085838 -0.0049566" quat="0.479044 0.515636 -0.513069 0.491322" mass="0.3292" diaginertia="0.000360258 0.000311068 0.000214974"/>
                      <joint name="right_j6" axis="0 0 1" range="-4.7124 4.7124"/>
                      <body name="right_hand" pos="0 0 0.0245" quat="0.707107 0 0 0.707107">
                        <geom name="gripper_base" class="collider" group="1" type="box" size="0.029 0.035 0.053" pos="0.0051 0.0004 0.0544" quat="0.536711 0.550628 -0.4463 0.457784" rgba="0 0 0 0"/>
                        <body name="hand" pos="0 0 0.12" quat="-0.707107 0 0.707107 0">
                          <site name="endEffector" pos="0.04 0 0" rgba="1 1 1 0"/>
                          <body name="rightclaw" pos="0 -0.05 0">
                            <inertial pos="0 0 0" mass="0.0162" diaginertia="1.2636e-06 1.215e-05 1.09836e-05"/>
                            <joint name="r_close" type="slide" axis="0 1 0" range="0 0.04" damping="1000" armature="100"/>
                            <geom name="rightclaw_it" class="finger" group="4" solimp="0.8 0.9 0.01" solref="0.02 1"/>
                            <site name="rightEndEffector" pos="0.045 0 0" rgba="1 0 0 0"/>
                            <body name="rightpad" pos="0 0.003 0">
                              <geom name="rightpad_geom" class="finger" group="1" solimp="0.95 0.99 0.01" solref="0.01 1" friction="2 0.1 0.002"/>
                            </body>
                          </body>
                          <body name="leftclaw" pos="0 0.05 0">
                            <inertial pos="0 0 0" mass="0.0162" diaginertia="1.2636e-06 1.215e-05 1.09836e-05"/>
                            <joint name="l_close" type="slide" axis="0 1 0" range="-0.03 0" damping="1000" armature="100"/>
                            <geom name="leftclaw_it" class="finger" group="4" solimp="0.8 0.9 0.01" solref="0.02 1"/>
                            <site name="leftEndEffector" pos="0.045 0 0" rgba="1 0 0 0"/>
                            <body name="leftpad" pos="0 -0.003 0">
                              <geom name="leftpad_geom" class="finger" group="1" solimp="0.95 0.99 0.01" solref="0.01 1" friction="2 0.1 0.002"/>
                            </body>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="mocap" mocap="true">
      <site name="mocap" rgba="0 0.5 0.5 0"/>
    </body>
)";

const char* kFooter = R"(
  </worldbody>
  <actuator>
    <position joint="r_close" kp="400" ctrllimited="true" ctrlrange="-1 1"/>
    <position joint="l_close" kp="400" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
  <equality>
    <weld body1="mocap" body2="hand" solref="0.02 1"/>
  </equality>
</mujoco>
)";

// A flat table top at z = 0 with a metal rim (drawer-open, soccer).
const char* kFlatTable = R"(
    <body name="tablelink" pos="0 0.6 0">
      <geom type="box" size="0.7 0.4 0.46" pos="0 0 -0.46" material="wood" conaffinity="1"/>
    </body>
    <body name="RetainingWall" pos="0 0.6 0.06">
      <geom class="fixture" size="0.7 0.01 0.06" pos="0 -0.39 0" material="metal"/>
      <geom class="fixture" size="0.7 0.01 0.06" pos="0 0.39 0" material="metal"/>
      <geom class="fixture" size="0.01 0.38 0.06" pos="-0.69 0 0" material="metal"/>
      <geom class="fixture" size="0.01 0.38 0.06" pos="0.69 0 0" material="metal"/>
    </body>
)";

// A table top 5 cm thick (top at z = 0.05) with a 16 x 16 cm hole centred at (0, 0.84),
// whose floor is at z = 0 (sweep-into).
const char* kTableWithHole = R"(
    <body name="tablelink" pos="0 0.6 0">
      <geom class="fixture" size="0.08 0.28 0.05" pos="0 -0.12 0" material="wood"/>
      <geom class="fixture" size="0.31 0.4 0.05" pos="-0.39 0 0" material="wood"/>
      <geom class="fixture" size="0.31 0.4 0.05" pos="0.39 0 0" material="wood"/>
      <geom class="fixture" size="0.08 0.04 0.05" pos="0 0.36 0" material="wood"/>
      <geom type="box" size="0.7 0.4 0.015" pos="0 0 -0.065" material="wood"/>
      <geom class="fixture" group="4" size="0.7 0.4 0.46" pos="0 0 -0.46" material="invisible"/>
    </body>
)";

const char* kDrawer = R"(
    <body name="drawer" pos="0 0.9 0" childclass="part">
      <body>
        <body name="drawercase_link" pos="0 0 0.084">
          <geom rgba="0.4 0.65 0.4 1" size="0.008 0.1 0.084" pos="-0.11 0 0"/>
          <geom rgba="0.4 0.65 0.4 1" size="0.008 0.1 0.084" pos="0.11 0 0"/>
          <geom rgba="0.4 0.65 0.4 1" size="0.102 0.008 0.076" pos="0 0.092 -0.008"/>
          <geom rgba="0.4 0.65 0.4 1" size="0.102 0.092 0.014" pos="0 -0.008 -0.07"/>
          <geom rgba="0.4 0.65 0.4 1" size="0.102 0.1 0.008" pos="0 0 0.076"/>
          <body name="drawer_link" pos="0 -0.01 0.006">
            <inertial pos="0 -0.0615789 -0.00210526" quat="0.505507 0.494411 -0.494431 0.505528" mass="0.38" diaginertia="0.00392953 0.00274959 0.00170839"/>
            <joint name="goal_slidey" type="slide" axis="0 1 0" range="-0.16 0" damping="2"/>
            <geom rgba="0.3 0.55 0.32 1" size="0.1 0.008 0.052" pos="0 -0.082 0.008"/>
            <geom rgba="0.3 0.55 0.32 1" size="0.1 0.008 0.052" pos="0 0.082 0.008"/>
            <geom rgba="0.3 0.55 0.32 1" size="0.008 0.074 0.052" pos="-0.092 0 0.008"/>
            <geom rgba="0.3 0.55 0.32 1" size="0.008 0.074 0.052" pos="0.092 0 0.008"/>
            <geom rgba="0.3 0.55 0.32 1" size="0.1 0.09 0.008" pos="0 0 -0.052"/>
            <geom type="capsule" rgba="0.75 0.75 0.75 1" size="0.009 0.03" pos="-0.05 -0.12 0" euler="1.571 0 0"/>
            <geom type="capsule" rgba="0.75 0.75 0.75 1" size="0.009 0.03" pos="0.05 -0.12 0" euler="1.57 0 0"/>
            <geom name="objGeom" type="capsule" rgba="0.75 0.75 0.75 1" size="0.009 0.05" pos="0 -0.15 0" euler="0 1.57 0"/>
          </body>
        </body>
      </body>
    </body>
)";

const char* kCube = R"(
    <body name="obj" pos="0 0.6 0.02">
      <joint name="objjoint" type="free" limited="false" damping="0" armature="0"/>
      <inertial pos="0 0 0" mass="0.01" diaginertia="100000 100000 100000"/>
      <geom name="objGeom" type="box" size="0.02 0.02 0.02" contype="1" conaffinity="1" condim="4" friction="1 0.1 0.002" solimp="0.99 0.99 0.01" solref="0.01 1" rgba="0.1 0.75 0.2 1"/>
    </body>
    <site name="goal" pos="0 0.84 0.02" size="0.03" rgba="1 1 1 0"/>
)";

// The ball carries a checker texture so that its rolling shows in images. The goal is its
// four collision panels: translucent blue net at the sides and back, a white top.
const char* kBallAndGoal = R"(
    <body name="soccer_ball" pos="0 0.6 0.03">
      <joint type="free" limited="false" damping="0" armature="0"/>
      <body name="soccer_ball1">
        <inertial pos="0 0 0" mass="0.04" diaginertia="1.0816e-05 1.0816e-05 1.0816e-05"/>
        <geom type="sphere" size="0.026" contype="1" conaffinity="1" condim="3" solimp="0.99 0.99 0.01" solref="0.01 1" material="ball"/>
      </body>
    </body>
    <body name="goal_whole" pos="0 0.9 0" childclass="part">
      <body name="soccer_goal">
        <geom rgba="0 0.4 0.6 0.6" size="0.0062 0.062 0.096" pos="0.0965 -0.0116 0.0758" quat="0.992374 0.123264 0 0"/>
        <geom rgba="0 0.4 0.6 0.6" size="0.0062 0.062 0.096" pos="-0.0965 -0.0116 0.0758" quat="0.992374 0.123264 0 0"/>
        <geom rgba="0 0.4 0.6 1" size="0.0072 0.088 0.103" pos="0 0.0312 0.0825" quat="0.420737 0.568314 0.420737 0.568314"/>
        <geom rgba="0.85 0.85 0.85 1" size="0.0057 0.0386 0.0905" pos="0.0002 -0.025 0.159" quat="0 0.707107 0 0.707107"/>
      </body>
    </body>
)";

const char* kBallAsset = R"(
  <asset>
    <texture name="ball_tex" type="cube" builtin="checker" rgb1="0.85 0.85 0.85" rgb2="0.15 0.15 0.15" width="32" height="32"/>
    <material name="ball" texture="ball_tex" shininess="0.1" specular="0.5"/>
  </asset>
)";

std::string scene(const char* table, const char* objects, const char* extra_assets = "") {
  std::string xml = kHeader;
  xml += table;
  xml += kRobot;
  xml += objects;
  xml += kFooter;
  // Extra assets go right after <mujoco ...>: MJCF allows several <asset> sections.
  const size_t after_root = xml.find('\n') + 1;
  xml.insert(after_root, extra_assets);
  return xml;
}

}  // namespace

std::string builtin_drawer_scene() { return scene(kFlatTable, kDrawer); }
std::string builtin_sweep_into_scene() { return scene(kTableWithHole, kCube); }
std::string builtin_soccer_scene() { return scene(kFlatTable, kBallAndGoal, kBallAsset); }

}  // namespace erlvlm::env::metaworld
