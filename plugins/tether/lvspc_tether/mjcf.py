"""The MuJoCo model of the tethered mass, generated from :mod:`lvspc_tether.geometry`.

A slider on a horizontal rail (one actuated prismatic joint) carries a chain of ``N_LINKS`` capsules on
unsprung hinge joints, ending in the mass. MuJoCo 4 has no ``<composite>`` or cable plugin; a hinge chain
with ``implicitfast`` and a little armature was the stable option (FIELD-NOTES; the timestep: ``geometry``). Contacts
are disabled: the target is not a physical obstacle (touching it is detected geometrically and ends the
episode), and a folding planar chain may pass through itself without changing what the camera sees.

Every geom is flat-shaded (emissive, no lights, no shadows) so that one 64×64 frame costs about a
millisecond and gray levels are exactly those in ``geometry``. Drawn-only geoms (thick tether, rail, target)
have no mass and no collision.
"""

from __future__ import annotations

import functools

import mujoco

from lvspc_tether import geometry as g

#: Body and site names the env addresses (the qpos layout is [slider, hinge_0 … hinge_{N-1}]).
SLIDER_JOINT = "slider"
CART_BODY = "cart"
MASS_BODY = "mass"
TARGET_BODY = "target"
ACTUATOR = "push"


def link_body(i: int) -> str:
    return f"link{i}"


def _gray(v: float) -> str:
    return f"{v:.4g} {v:.4g} {v:.4g} 1"


def _material(name: str, gray: float) -> str:
    # With every light off MuJoCo still adds 0.3·rgb of ambient, so emission 0.7 renders exactly rgba (flat).
    return f'<material name="{name}" rgba="{_gray(gray)}" emission="0.7" specular="0" shininess="0"/>'


def _chain(i: int) -> str:
    """Link i (its hinge at the top), with link i+1 or the mass nested at its bottom end."""
    length = g.LINK_LENGTH
    link_mass = g.TETHER_MASS / g.N_LINKS
    child = _chain(i + 1) if i + 1 < g.N_LINKS else _mass_body()
    pos = "0 0 0" if i == 0 else f"0 0 {-length:.6g}"
    return f"""
      <body name="{link_body(i)}" pos="{pos}">
        <joint name="hinge{i}" type="hinge" axis="0 1 0" damping="{g.HINGE_DAMPING}" armature="{g.HINGE_ARMATURE}"/>
        <geom name="tether{i}" type="capsule" fromto="0 0 0 0 0 {-length:.6g}" size="{g.TETHER_RADIUS}"
              mass="{link_mass:.6g}" group="3" rgba="1 0 0 1"/>
        <geom name="tether_draw{i}" type="capsule" fromto="0 0 0 0 0 {-length:.6g}" size="{g.TETHER_DRAW_RADIUS}"
              mass="0" contype="0" conaffinity="0" material="tether"/>
        {child}
      </body>"""


def _mass_body() -> str:
    return f"""
        <body name="{MASS_BODY}" pos="0 0 {-g.LINK_LENGTH:.6g}">
          <geom name="mass" type="sphere" pos="0 0 {-g.MASS_RADIUS}" size="{g.MASS_RADIUS}" mass="{g.MASS}"
                material="mass"/>
          <site name="mass_centre" pos="0 0 {-g.MASS_RADIUS}" size="0.01"/>
        </body>"""


@functools.cache
def model_xml(timestep: float = g.TIMESTEP) -> str:
    """MJCF text of the tethered mass (the target starts at the origin; the env moves it per trial)."""
    cam_z = 0.5 * (g.VIEW_Y[0] + g.VIEW_Y[1])
    cam_x = 0.5 * (g.VIEW_X[0] + g.VIEW_X[1])
    rail_half_len = 0.5 * (g.VIEW_X[1] - g.VIEW_X[0])
    cw, ch = g.CART_HALF_SIZE
    return f"""
<mujoco model="tethered_mass">
  <compiler angle="radian"/>
  <option timestep="{timestep}" integrator="implicitfast" gravity="0 0 {-g.GRAVITY}">
    <flag contact="disable"/>
  </option>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <headlight active="0" ambient="0 0 0" diffuse="0 0 0" specular="0 0 0"/>
    <global offwidth="{g.IMAGE_SIZE}" offheight="{g.IMAGE_SIZE}"/>
  </visual>
  <asset>
    <texture name="backdrop" type="skybox" builtin="flat" rgb1="{_gray(g.BACKGROUND_GRAY)[:-2]}"
             rgb2="{_gray(g.BACKGROUND_GRAY)[:-2]}" width="8" height="8"/>
    {_material("rail", g.RAIL_GRAY)}
    {_material("cart", g.CART_GRAY)}
    {_material("tether", g.TETHER_GRAY)}
    {_material("mass", g.MASS_GRAY)}
    {_material("target", g.TARGET_GRAY)}
  </asset>
  <worldbody>
    <camera name="{g.CAMERA}" mode="fixed" projection="orthographic" fovy="{g.CAMERA_FOVY:.6g}"
            pos="{cam_x:.6g} -5 {cam_z:.6g}" xyaxes="1 0 0 0 0 1"/>
    <geom name="rail" type="box" pos="0 0.4 {g.RAIL_Y}" size="{rail_half_len} 0.01 {g.RAIL_HALF_HEIGHT}"
          contype="0" conaffinity="0" material="rail"/>
    <body name="{TARGET_BODY}" mocap="true" pos="0 0.3 0">
      <geom name="target" type="sphere" size="{g.TARGET_RADIUS}" mass="0" contype="0" conaffinity="0" material="target"/>
    </body>
    <body name="{CART_BODY}" pos="0 0 {g.RAIL_Y}">
      <joint name="{SLIDER_JOINT}" type="slide" axis="1 0 0" limited="true"
             range="{g.SLIDER_RANGE[0]} {g.SLIDER_RANGE[1]}" solreflimit="0.005 1" damping="{g.SLIDER_DAMPING}"/>
      <geom name="cart" type="box" pos="0 0.2 0" size="{cw} 0.05 {ch}" mass="{g.SLIDER_MASS}" material="cart"/>
      {_chain(0)}
    </body>
  </worldbody>
  <actuator>
    <motor name="{ACTUATOR}" joint="{SLIDER_JOINT}" gear="{g.FORCE_GEAR}" ctrllimited="true"
           ctrlrange="{-g.CONTROL_LIMIT} {g.CONTROL_LIMIT}"/>
  </actuator>
</mujoco>
"""


def build_model(timestep: float = g.TIMESTEP) -> mujoco.MjModel:
    """A fresh compiled model (each env owns one: the target's mocap pose lives in its MjData)."""
    return mujoco.MjModel.from_xml_string(model_xml(timestep))
