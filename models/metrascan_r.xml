<!--
  Creaform MetraSCAN-R laser line scanner, included at the FANUC flange (s430iw.xml).

  Frame: the flange frame. z is the approach axis (towards the part); the laser lines fan out
  in planes containing z; the two cameras sit on the scanner's y axis, either side of the
  laser emitter. Distances from the thesis (Table 2): the scanner reference is 393.6 mm from
  the flange, the beam point (laser-line crossing, nominal stand-off) 400 mm beyond it.
  Camera baseline and housing sizes are documented estimates (no datasheet available); the
  scanner spec in allscan_sim.scanner can move the emitter and cameras.
-->
<mujocoinclude>
  <body name="metrascan_r">
    <geom class="visual_dark" type="cylinder" fromto="0 0 0 0 0 0.06" size="0.075"/>
    <geom class="visual" type="box" pos="0 0 0.19" size="0.055 0.07 0.13" material="scanner_grey"/>
    <geom class="visual" type="box" pos="0 0 0.355" size="0.045 0.2 0.0386" material="scanner_grey"/>
    <geom class="visual" type="cylinder" fromto="0 0.16 0.37 0 0.16 0.3936" size="0.025" material="lens"/>
    <geom class="visual" type="cylinder" fromto="0 -0.16 0.37 0 -0.16 0.3936" size="0.025" material="lens"/>
    <geom class="visual" type="cylinder" fromto="0 0 0.37 0 0 0.3936" size="0.018" material="lens"/>
    <geom class="collision" type="cylinder" fromto="0 0 0 0 0 0.06" size="0.075"/>
    <geom class="collision" type="box" pos="0 0 0.19" size="0.06 0.075 0.13"/>
    <geom class="collision" type="box" pos="0 0 0.355" size="0.05 0.205 0.0386"/>
    <site name="scanner" pos="0 0 0.3936"/>
    <site name="emitter" pos="0 0 0.3936"/>
    <site name="camera_left" pos="0 0.16 0.3936"/>
    <site name="camera_right" pos="0 -0.16 0.3936"/>
    <site name="beam" pos="0 0 0.7936" rgba="1 0 1 1" size="0.008"/>
  </body>
</mujocoinclude>
