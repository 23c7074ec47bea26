<!--
  Peg-in-hole scene of the MuJoCo recovery experiment (docs/mujoco.md,
  experiments/revdmp/experiments/mujoco_sim.hpp). Units: m, kg, s, N.

  Peg: a square box, half-width 5 mm, 40 mm long, on a free joint. Its body
  frame is at the tip (the centre of its bottom face, site "tip"): the point
  the movement primitive's reference pose is applied to. Mass 0.5 kg and
  inertia 2e-4 kg m^2 are the apparent Cartesian mass and inertia of a robot's
  end effector carrying the peg, not those of the steel part alone. The peg is
  carried by a Cartesian impedance computed by the driver each MuJoCo step
  (a wrench in xfrc_applied, gravity compensated; gains in the config).

  Hole ("hole" body, static): a square hole of half-width r = 5.5 mm
  (radial clearance 0.5 mm), 10 mm deep, with a 45-degree chamfer 1.5 mm wide
  at the top edge. MuJoCo has no concave primitive, so the hole is composed of
  convex boxes around it (per side: a wall, a top plate and a chamfer box
  tilted by 45 degrees), and a bottom plate. The body frame is at the centre
  of the hole's opening on the top surface, z along the hole's axis (up):
  the driver sets body_pos / body_quat per trial (lateral offset, tilt).
  Geom names carry their side (px_, nx_, py_, ny_: the +x, -x, +y, -y side):
  the loader measures the clearance from px_wall etc. and the depth from
  "bottom", and a config may change the clearance by moving each side's
  geoms along its normal.

  Derived numbers (r = 0.0055, chamfer w = 0.0015, wall thickness W = 0.01,
  depth D = 0.01, chamfer box half-thickness t = 0.002):
    wall:    x in [r, r+W],   z in [-D, -w]
    top:     x in [r+w, r+W], z in [-w, 0]
    chamfer: inner face from (r, -w) to (r+w, 0); half-sizes (w/sqrt2, r+w, t),
             centre = face centre - t * normal = (r + w/2 + t/sqrt2, -w/2 - t/sqrt2)
    bottom:  top face at z = -D

  Contact: friction 0.3 (sliding), 0.005 (torsional), 1e-4 (rolling), condim
  3; solref (0.002 s, damping ratio 1): a time constant of 4 MuJoCo steps at the
  default timestep 0.5 ms (MuJoCo asks for at least 2); solimp defaults.
  Gravity 9.81 m/s^2 along -z. Timestep 0.5 ms (2 kHz), Euler integrator;
  the driver may override the timestep (mujoco.timestep).
-->
<mujoco model="peg_in_hole">
  <compiler angle="degree"/>
  <option timestep="0.0005" gravity="0 0 -9.81" integrator="Euler" cone="pyramidal"/>
  <size nconmax="200" njmax="600"/>
  <default>
    <geom type="box" condim="3" friction="0.3 0.005 0.0001" solref="0.002 1" contype="1" conaffinity="1"/>
  </default>
  <worldbody>
    <body name="hole" pos="0 0 0">
      <geom name="bottom" size="0.0155 0.0155 0.0025" pos="0 0 -0.0125"/>
      <geom name="px_wall" size="0.005 0.0155 0.00425" pos="0.0105 0 -0.00575"/>
      <geom name="nx_wall" size="0.005 0.0155 0.00425" pos="-0.0105 0 -0.00575"/>
      <geom name="py_wall" size="0.0155 0.005 0.00425" pos="0 0.0105 -0.00575"/>
      <geom name="ny_wall" size="0.0155 0.005 0.00425" pos="0 -0.0105 -0.00575"/>
      <geom name="px_top" size="0.00425 0.0155 0.00075" pos="0.01125 0 -0.00075"/>
      <geom name="nx_top" size="0.00425 0.0155 0.00075" pos="-0.01125 0 -0.00075"/>
      <geom name="py_top" size="0.0155 0.00425 0.00075" pos="0 0.01125 -0.00075"/>
      <geom name="ny_top" size="0.0155 0.00425 0.00075" pos="0 -0.01125 -0.00075"/>
      <geom name="px_chamfer" size="0.00106066 0.007 0.002" pos="0.00766421 0 -0.00216421" euler="0 -45 0"/>
      <geom name="nx_chamfer" size="0.00106066 0.007 0.002" pos="-0.00766421 0 -0.00216421" euler="0 45 0"/>
      <geom name="py_chamfer" size="0.007 0.00106066 0.002" pos="0 0.00766421 -0.00216421" euler="45 0 0"/>
      <geom name="ny_chamfer" size="0.007 0.00106066 0.002" pos="0 -0.00766421 -0.00216421" euler="-45 0 0"/>
    </body>
    <body name="peg" pos="0 0 0.05">
      <freejoint name="peg_free"/>
      <inertial pos="0 0 0.02" mass="0.5" diaginertia="2e-4 2e-4 2e-4"/>
      <geom name="peg" size="0.005 0.005 0.02" pos="0 0 0.02"/>
      <site name="tip" pos="0 0 0" size="0.001"/>
    </body>
  </worldbody>
</mujoco>
