"""
Headless pictures of simulated grasps: MuJoCo's offscreen renderer, else matplotlib.

``render_state`` draws the model in a stored state (``TrialResult.snapshot``, the end of the
hold). It uses MuJoCo's offscreen OpenGL renderer (``mujoco.Renderer``) through EGL, which
works headless on this machine (Mesa's software EGL; ``MUJOCO_GL=egl`` is chosen by
``model.import_mujoco`` when an EGL library is found; OSMesa is not installed here). Where no
OpenGL context can be made the picture falls back to a matplotlib drawing (Agg canvas) of the
object's mesh and the gripper boxes at their simulated poses. ``tile_images`` joins pictures
into one image with a caption per tile, written with Pillow.
"""

import math

import numpy as np

#: Size of one rendered tile, pixels.
TILE_SIZE = (480, 360)


def render_state(simulator, qpos, size=TILE_SIZE):
    """
    Return an RGB picture of the model in a given state, and the method used.

    Parameters
    ----------
    simulator : GraspSimulator
        The simulator whose model the state belongs to (built with ``visual=True``).
    qpos : (q,) float64
        Joint positions (``TrialResult.snapshot``).
    size : (int, int)
        Width and height, pixels.

    Returns
    -------
    image : (height, width, 3) uint8
    method : str
        ``'mujoco-egl'`` or ``'matplotlib'``.

    """
    sim = simulator.sim
    mujoco = sim.mujoco
    data = mujoco.MjData(sim.model)
    data.qpos[:] = qpos
    mujoco.mj_forward(sim.model, data)
    try:
        return _render_mujoco(sim, data, size), 'mujoco-egl'
    except Exception:  # no OpenGL context (no EGL library, no display): draw with matplotlib
        return _render_matplotlib(simulator, data, size), 'matplotlib'


def _camera(sim, data):
    """Return a free camera on the object, looking along the hand's x (pads left and right)."""
    mujoco = sim.mujoco
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = data.xpos[sim.hand_body]
    camera.distance = 2.0 * sim.object_size + 0.12
    forward = data.xmat[sim.hand_body].reshape(3, 3)[:, 0]
    elevation = math.degrees(math.asin(max(-1.0, min(1.0, float(forward[2])))))
    camera.azimuth = math.degrees(math.atan2(float(forward[1]), float(forward[0]))) + 20.0
    camera.elevation = max(-70.0, min(-15.0, elevation - 20.0))
    return camera


def _render_mujoco(sim, data, size):
    mujoco = sim.mujoco
    width, height = size
    renderer = mujoco.Renderer(sim.model, height=height, width=width)
    try:
        # Default groups 0-2: the gripper (0) and the visual mesh (1); pieces (3) hidden.
        renderer.update_scene(data, camera=_camera(sim, data))
        image = renderer.render()
    finally:
        renderer.close()
    return np.asarray(image, dtype=np.uint8).copy()


def _render_matplotlib(simulator, data, size):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    sim = simulator.sim
    model = sim.model
    width, height = size
    figure = Figure(figsize=(width / 100.0, height / 100.0), dpi=100)
    canvas = FigureCanvasAgg(figure)
    axes = figure.add_subplot(projection='3d')
    body = sim.object_body
    rotation = data.xmat[body].reshape(3, 3)
    vertices = simulator.vertices @ rotation.T + data.xpos[body]
    faces = simulator.faces
    if len(faces) > 3000:
        faces = faces[np.linspace(0, len(faces) - 1, 3000).astype(int)]
    axes.add_collection3d(Poly3DCollection(vertices[faces], facecolor=(0.85, 0.75, 0.55),
                                           edgecolor='none', alpha=0.9))
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    box_faces = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4],
                 [1, 3, 7, 5]]
    for geom in sim.gripper_geoms:
        half = model.geom_size[geom].copy()
        if model.geom_type[geom] != int(sim.mujoco.mjtGeom.mjGEOM_BOX):
            half[1] = max(half[1], 1e-4)
        points = (corners * half) @ data.geom_xmat[geom].reshape(3, 3).T + data.geom_xpos[geom]
        color = tuple(model.geom_rgba[geom][:3])
        axes.add_collection3d(Poly3DCollection([points[f] for f in box_faces], facecolor=color,
                                               edgecolor='k', linewidths=0.3, alpha=0.6))
    centre = data.xpos[sim.hand_body]
    half = 0.6 * float(np.max(np.ptp(vertices, axis=0))) + 0.03
    axes.set_xlim(centre[0] - half, centre[0] + half)
    axes.set_ylim(centre[1] - half, centre[1] + half)
    axes.set_zlim(centre[2] - half, centre[2] + half)
    axes.set_box_aspect((1, 1, 1))
    axes.view_init(elev=25.0, azim=135.0)
    axes.set_axis_off()
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[:, :, :3]
    return image.copy()


def tile_images(images, captions, columns=3):
    """
    Return one RGB image with the pictures as tiles and a caption above each.

    Parameters
    ----------
    images : sequence of (h, w, 3) uint8
        Pictures of equal size.
    captions : sequence of str
        One line per picture.
    columns : int
        Tiles per row.

    """
    from PIL import Image
    from PIL import ImageDraw
    if not images:
        raise ValueError('no picture to tile')
    height, width = images[0].shape[:2]
    caption = 22
    columns = max(1, min(columns, len(images)))
    rows = (len(images) + columns - 1) // columns
    sheet = Image.new('RGB', (columns * width, rows * (height + caption)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for index, (image, text) in enumerate(zip(images, captions)):
        row, column = divmod(index, columns)
        x, y = column * width, row * (height + caption)
        sheet.paste(Image.fromarray(np.asarray(image, dtype=np.uint8)), (x, y + caption))
        draw.text((x + 6, y + 5), text, fill=(0, 0, 0))
    return np.asarray(sheet)
