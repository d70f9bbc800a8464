<!-- Scene wrapper for a frankmj model folder: open this file in MuJoCo's viewer. -->
<mujoco model="frankmj scene">
  <include file="model.xml"/>
  <statistic center="0.1 0 0.1" extent="0.2"/>
  <visual>
    <rgba haze="0.15 0.25 0.35 1"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="512"/>
  </asset>
</mujoco>
