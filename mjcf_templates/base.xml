<!-- Base scene that frankmj's MJCF writer loads and extends (options, defaults, visual, lights).
     SI units; Badin frame: +x posterior, +y subject's right, +z superior. -->
<mujoco model="frankmj">
  <compiler angle="radian" autolimits="true"/>
  <!-- 3D flex elasticity in MuJoCo 4 needs the position-implicit "discrete" integrator. -->
  <option timestep="0.005" integrator="discrete" solver="Newton" gravity="0 0 -9.8"/>
  <size memory="512M"/>
  <visual>
    <global offwidth="1280" offheight="960" azimuth="90" elevation="-10"/>
    <quality shadowsize="0"/>
    <map znear="0.005" zfar="5"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
    <scale framelength="0.01" framewidth="0.001"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0" group="1"/>
    <site size="0.0006" group="4" rgba="0.2 0.6 1 1"/>
    <tendon width="0.0003" rgba="0.8 0.15 0.15 1"/>
    <default class="bone">
      <geom type="mesh" rgba="0.92 0.88 0.78 1"/>
    </default>
    <default class="stop">
      <geom group="3" rgba="0.2 0.8 0.2 0.3"/>
    </default>
  </default>
  <worldbody>
    <light name="key" pos="0.3 0.4 0.4" dir="-0.5 -0.6 -0.5" directional="true" diffuse="0.5 0.5 0.5"/>
    <light name="fill" pos="0.3 -0.4 0.3" dir="-0.5 0.6 -0.4" directional="true" diffuse="0.3 0.3 0.3"/>
    <camera name="midsagittal" pos="0.1 -0.45 0.1" xyaxes="1 0 0 0 0 1" fovy="20"/>
    <camera name="oblique" pos="-0.12 -0.26 0.19" xyaxes="0.7634 -0.6459 0 0.1650 0.1950 0.9668" fovy="25"/>
  </worldbody>
</mujoco>
