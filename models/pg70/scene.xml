<!-- The PG 70 alone, hanging 0.4 m above a floor with its jaws pointing down. -->
<mujoco model="pg70 scene">
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="100"/>

  <asset>
    <model name="pg70" file="pg70.xml"/>
  </asset>

  <worldbody>
    <light pos="0 0 2" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="1 1 0.05" type="plane" rgba="0.3 0.32 0.34 1"/>
    <frame pos="0 0 0.4" quat="0 1 0 0">
      <attach model="pg70" body="base" prefix="pg70_"/>
    </frame>
  </worldbody>
</mujoco>
