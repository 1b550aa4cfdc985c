"""
Headless pictures of a decomposition and of planned grasps (PNG, matplotlib Agg canvas).

One figure: the mesh, shaded and coloured by the surface type of its region (colours as in the
RViz markers of ``msg_adapters.markers``), with the top grasps drawn as gripper outlines at
their poses: the two pads (filled rectangles), the fingers (box edges) and the palm face, each
labelled with its rank and quality. A side panel holds the surface-type legend and a table of
the drawn grasps. Figures are drawn on an Agg canvas directly (no pyplot, no global backend
change), so nothing here needs a display or ROS.

Gripper frame (PlanGrasps.srv): origin midway between the pad centres, +z approach, +y closing,
x = y cross z; pads ``pad_width`` along x by ``pad_length`` along z at y = -+opening/2; fingers
``finger_width`` (x) by ``finger_thickness`` (y) from the palm face (z = pad_length/2 -
finger_depth) to the fingertip (z = pad_length/2); palm ``palm_depth`` (x) by ``palm_width``
(y), its face towards the object at the fingers' root.
"""

import os
import pathlib
import textwrap

from matplotlib import patches
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import proj3d
from mpl_toolkits.mplot3d.art3d import Line3DCollection
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
import numpy as np
from quadgrasp_core.errors import ParameterError
from quadgrasp_core.grasping.approach import pregrasp_positions
from quadgrasp_core.presentation.files import open_temporary
from quadgrasp_core.presentation.palette import SURFACE_COLORS

#: Display names of the surface types, indexed by the SURFACE_* numbers of PlanGrasps.srv.
SURFACE_NAMES = (
    'other', 'plane', 'ellipsoid', 'elliptic cylinder', 'hyperboloid (one sheet)',
    'hyperboloid (two sheets)', 'elliptic cone', 'elliptic paraboloid', 'hyperbolic paraboloid',
    'parabolic cylinder', 'hyperbolic cylinder',
)

#: Colour of the mesh when no decomposition is given.
PLAIN_COLOR = (0.75, 0.75, 0.72)

#: Line colours of the drawn grasps by rank (dark, so they stand out from the surface colours).
GRASP_COLORS = (
    (0.05, 0.05, 0.05),  # black
    (0.75, 0.00, 0.10),  # crimson
    (0.00, 0.20, 0.65),  # navy
    (0.45, 0.05, 0.55),  # purple
    (0.00, 0.45, 0.30),  # dark teal
    (0.55, 0.30, 0.00),  # brown
    (0.85, 0.00, 0.55),  # deep pink
    (0.25, 0.25, 0.25),  # dark grey
)

# Half size of the view cube over the object's half size, at most (grippers beyond: clipped).
_VIEW_MARGIN = 1.6

#: Default number of grasps drawn.
DEFAULT_DRAWN_GRASPS = 5

# View direction of the 3D panel (degrees): from +x, -y and above, where the built-in objects
# show their features (duck's head, mug's handle).
_ELEVATION, _AZIMUTH = 22.0, -55.0
# Figure size in inches and resolution: 1200 x 800 pixels.
_FIGURE_SIZE, _DPI = (12.0, 8.0), 100
# Flat shading: ambient part, a key light from the upper left of the viewer and a weaker fill
# light from the viewer (weights of the three, summing to 1 for a face lit by both).
_AMBIENT, _KEY, _FILL = 0.55, 0.3, 0.2
_KEY_ELEVATION, _KEY_AZIMUTH_OFFSET = 50.0, -30.0


def _grasp_attr(grasp, name):
    """Return attribute ``name`` of a grasp object or mapping."""
    if isinstance(grasp, dict):
        return grasp[name]
    return getattr(grasp, name)


def gripper_boxes(gripper, opening_width):
    """
    Return the gripper's pads, fingers and palm face in the gripper frame.

    Parameters
    ----------
    gripper : quadgrasp_core.gripper.Gripper
        Dimensions, metres.
    opening_width : float, metres
        Distance between the pad faces.

    Returns
    -------
    pads : (2, 4, 3) float64, metres
        Corners of the pad rectangles (pad at -y first), in order around each rectangle.
    fingers : (2, 8, 3) float64, metres
        Corners of the finger boxes; corner k has x, y, z from bits 0, 1, 2 of k (low, high).
    palm : (4, 3) float64, metres
        Corners of the palm face towards the object, in order around it.

    """
    half = 0.5 * float(opening_width)
    hx, hz = 0.5 * gripper.pad_width, 0.5 * gripper.pad_length
    tip = hz
    root = hz - gripper.finger_depth
    pads, fingers = [], []
    for side in (-1.0, 1.0):
        y = side * half
        pads.append([(-hx, y, -hz), (hx, y, -hz), (hx, y, hz), (-hx, y, hz)])
        y_out = side * (half + gripper.finger_thickness)
        xs = (-0.5 * gripper.finger_width, 0.5 * gripper.finger_width)
        ys = (min(y, y_out), max(y, y_out))
        zs = (root, tip)
        fingers.append([(xs[k & 1], ys[(k >> 1) & 1], zs[(k >> 2) & 1]) for k in range(8)])
    px, py = 0.5 * gripper.palm_depth, 0.5 * gripper.palm_width
    palm = [(-px, -py, root), (px, -py, root), (px, py, root), (-px, py, root)]
    return (np.array(pads, dtype=np.float64), np.array(fingers, dtype=np.float64),
            np.array(palm, dtype=np.float64))


# The 12 edges of a box as pairs of corner indices (corner k: bits x, y, z).
_BOX_EDGES = ((0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7),
              (0, 4), (1, 5), (2, 6), (3, 7))


def gripper_segments(gripper, opening_width, position, rotation):
    """
    Return a grasp's drawing in the world frame.

    Returns pads (2, 4, 3), finger and approach-axis segments (s, 2, 3), palm-face segments
    (4, 2, 3) and the label anchor (3,), metres.
    """
    pads, fingers, palm = gripper_boxes(gripper, opening_width)
    rotation = np.asarray(rotation, dtype=np.float64)
    position = np.asarray(position, dtype=np.float64)

    def world(points):
        return points @ rotation.T + position

    segments = [fingers[f][list(edge)] for f in range(2) for edge in _BOX_EDGES]
    # The approach axis from the palm face to the origin, so the direction reads at a glance.
    segments.append(np.array([[0.0, 0.0, palm[0, 2]], [0.0, 0.0, 0.0]]))
    palm_segments = np.array([palm[[k, (k + 1) % 4]] for k in range(4)])
    # Label anchor on the approach axis, a little behind the pads (inside the clipped view).
    anchor = np.array([0.0, 0.0, -0.5 * gripper.pad_length - 0.25 * gripper.finger_depth])
    return world(pads), world(np.array(segments)), world(palm_segments), world(anchor)


def _region_boundaries(vertices, faces, face_labels, towards_viewer):
    """Return segments (s, 2, 3) of mesh edges between regions, on the side facing the viewer."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    owner = np.tile(np.arange(len(faces)), 3)
    edges = np.sort(edges, axis=1)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    edges, owner = edges[order], owner[order]
    same = np.all(edges[1:] == edges[:-1], axis=1)
    first, second = owner[:-1][same], owner[1:][same]
    between = face_labels[first] != face_labels[second]
    if not between.any():
        return np.zeros((0, 2, 3))
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    facing = np.cross(b - a, c - a) @ towards_viewer > 0.0
    keep = between & (facing[first] | facing[second])
    return vertices[edges[:-1][same][keep]]


def _direction(elevation, azimuth):
    """Return the unit vector (3,) of a view or light direction given in degrees."""
    elevation, azimuth = np.radians(elevation), np.radians(azimuth)
    return np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                     np.sin(elevation)])


def _shaded_colors(vertices, faces, base):
    """Return (m, 4) RGBA of flat-shaded faces with base colours (m, 3)."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, norms, out=np.zeros_like(normals), where=norms > 0)
    key = _direction(_KEY_ELEVATION, _AZIMUTH + _KEY_AZIMUTH_OFFSET)
    fill = _direction(_ELEVATION, _AZIMUTH)
    intensity = (_AMBIENT + _KEY * np.clip(normals @ key, 0.0, 1.0)
                 + _FILL * np.clip(normals @ fill, 0.0, 1.0))
    rgb = np.clip(base * intensity[:, None], 0.0, 1.0)
    return np.column_stack([rgb, np.ones(len(rgb))])


def _place_labels(axes, labels):
    """Draw grasp labels at 3D anchors, moving a label down while it would cover another."""
    projection = axes.get_proj()
    placed = []
    step = 20.0  # pixels between stacked labels
    for anchor, text, color in labels:
        x, y, _ = proj3d.proj_transform(anchor[0], anchor[1], anchor[2], projection)
        px, py = axes.transData.transform((x, y))
        offset = 0.0
        while any(abs(px - qx) < 95.0 and abs(py - offset - qy) < step for qx, qy in placed):
            offset += step
        placed.append((px, py - offset))
        axes.annotate(text, xy=(x, y), xytext=(4.0, -offset), textcoords='offset pixels',
                      color=color, fontsize=11, fontweight='bold', zorder=5, va='center',
                      bbox={'facecolor': 'white', 'edgecolor': color, 'alpha': 0.9, 'pad': 1.5},
                      arrowprops=({'arrowstyle': '-', 'color': color, 'linewidth': 0.8}
                                  if offset else None))


def _draw_plane(axes, coefficients, centre, half):
    """Draw the support plane as a translucent square around the view centre."""
    normal, offset = coefficients[:3], coefficients[3]
    norm = float(np.linalg.norm(normal))
    if not norm > 0.0 or not np.all(np.isfinite(coefficients)):
        return
    normal, offset = normal / norm, offset / norm
    point = centre - (normal @ centre + offset) * normal
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    corners = [point + half * (su * u + sv * v) for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    axes.add_collection3d(Poly3DCollection([corners], facecolors=[(0.55, 0.45, 0.35, 0.25)],
                                           edgecolors=[(0.4, 0.3, 0.2, 0.6)], linewidths=0.8,
                                           zorder=0), axlim_clip=True)


def render_figure(vertices, faces, face_labels=None, region_types=None, grasps=None, gripper=None,
                  title='', subtitle='', max_grasps=DEFAULT_DRAWN_GRASPS, note='',
                  support_plane=None):
    """
    Return a matplotlib Figure of the mesh coloured by region type with the top grasps.

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Mesh vertices.
    faces : (m, 3) integer
        Triangles, indices into ``vertices``.
    face_labels : (m,) integer, optional
        Region id of every face (``Decomposition.face_labels``); None: plain grey mesh.
    region_types : (r,) integer, optional
        SURFACE_* type of every region id (``[region.surface_type for region in regions]``);
        required with ``face_labels``.
    grasps : sequence or None
        None: a decomposition picture without a grasp panel; a sequence (possibly empty:
        "No grasps"): grasps, best first, with attributes (or keys) ``rank``, ``position`` (3,) m,
        ``rotation`` (3, 3) (columns gripper x, y, z), ``quality``, ``opening_width`` m, and
        optionally ``surface_type``; ``quadgrasp_core.grasping.planner.Grasp`` objects qualify.
    gripper : quadgrasp_core.gripper.Gripper, optional
        Dimensions of the drawn gripper; required when ``grasps`` is not empty.
    title, subtitle : str
        Figure title (e.g. the object's name) and a second line (e.g. counts).
    max_grasps : int
        Number of grasps drawn (the first ones of ``grasps``).
    note : str
        Text under the grasp table (e.g. why no grasp was found), wrapped to the panel.
    support_plane : scene.SupportPlane, (4,) float64 or None
        The scene's support plane, or its coefficients a, b, c, d (mesh frame, metres), drawn
        as a translucent square; grasps with a finite ``pregrasp_distance`` also get their
        approach drawn (a dotted line from the pre-grasp position to the grasp).

    Returns
    -------
    matplotlib.figure.Figure
        A figure with an Agg canvas (1200 x 800 pixels at 100 dpi).

    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise ParameterError(f'vertices must have shape (n, 3), n > 0; got {vertices.shape}')
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ParameterError(f'faces must have shape (m, 3), m > 0; got {faces.shape}')
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ParameterError('faces index vertices out of range')
    if not np.isfinite(vertices).all():
        raise ParameterError('vertices must be finite')
    planned = grasps is not None
    grasps = list(grasps or ())[:max(0, int(max_grasps))]
    if grasps and gripper is None:
        raise ParameterError('a gripper is needed to draw grasps')

    base = np.tile(np.asarray(PLAIN_COLOR), (len(faces), 1))
    types_present = {}
    if face_labels is not None:
        face_labels = np.asarray(face_labels, dtype=np.int64)
        region_types = np.asarray(region_types, dtype=np.int64)
        if face_labels.shape != (len(faces),):
            raise ParameterError(
                f'face_labels must have shape ({len(faces)},), got {face_labels.shape}')
        if face_labels.min() < 0 or face_labels.max() >= len(region_types):
            raise ParameterError('face_labels refer to regions missing from region_types')
        if region_types.min() < 0 or region_types.max() >= len(SURFACE_COLORS):
            raise ParameterError('region_types must be SURFACE_* numbers 0..10')
        face_types = region_types[face_labels]
        base = np.asarray(SURFACE_COLORS)[face_types]
        regions_used = np.unique(face_labels)
        for surface_type in np.unique(face_types):
            count = int(np.count_nonzero(region_types[regions_used] == surface_type))
            types_present[int(surface_type)] = count

    figure = Figure(figsize=_FIGURE_SIZE, dpi=_DPI, facecolor='white')
    FigureCanvasAgg(figure)
    axes = figure.add_axes((0.0, 0.0, 0.65, 0.9), projection='3d', computed_zorder=False)
    axes.view_init(elev=_ELEVATION, azim=_AZIMUTH)
    colors = _shaded_colors(vertices, faces, base)
    # Edges in the face colour hide the anti-aliasing seams between triangles.
    mesh = Poly3DCollection(vertices[faces], facecolors=colors, edgecolors=colors,
                            linewidths=0.3, zorder=1)
    axes.add_collection3d(mesh)
    if face_labels is not None:
        boundaries = _region_boundaries(vertices, faces, face_labels,
                                        _direction(_ELEVATION, _AZIMUTH))
        if len(boundaries):
            axes.add_collection3d(Line3DCollection(boundaries, colors=['0.15'],
                                                   linewidths=0.9, zorder=2))

    low, high = vertices.min(axis=0), vertices.max(axis=0)
    rows, outlines = [], []
    size = float(np.linalg.norm(high - low))
    for grasp in grasps:
        rank = int(_grasp_attr(grasp, 'rank'))
        quality = float(_grasp_attr(grasp, 'quality'))
        opening = float(_grasp_attr(grasp, 'opening_width'))
        position = np.asarray(_grasp_attr(grasp, 'position'), dtype=np.float64)
        rotation = np.asarray(_grasp_attr(grasp, 'rotation'), dtype=np.float64)
        surface = ''
        try:
            surface_type = int(_grasp_attr(grasp, 'surface_type'))
            surface = (SURFACE_NAMES[surface_type] if 0 <= surface_type < len(SURFACE_NAMES)
                       else str(surface_type))
        except (AttributeError, KeyError):
            pass
        text = f'#{rank:<3d}{quality:8.4f}{opening * 1000:7.1f} mm  {surface}'
        # A grasp turned 180 degrees about its approach axis has the same outline as its twin:
        # draw it once and label it with both ranks.
        twin = next((o for o in outlines
                     if np.linalg.norm(o['position'] - position) <= 1e-9 * size
                     and abs(o['opening'] - opening) <= 1e-9 * size
                     and o['rotation'][:, 2] @ rotation[:, 2] > 1.0 - 1e-9
                     and abs(o['rotation'][:, 1] @ rotation[:, 1]) > 1.0 - 1e-9), None)
        if twin is not None:
            twin['ranks'].append(rank)
            rows.append((twin['color'], text + f' (=#{twin["ranks"][0]})'))
            continue
        color = GRASP_COLORS[len(outlines) % len(GRASP_COLORS)]
        pads, segments, palm, anchor = gripper_segments(gripper, opening, position, rotation)
        axes.add_collection3d(Poly3DCollection(pads, facecolors=[color + (0.55,)] * 2,
                                               edgecolors=[color] * 2, linewidths=1.5,
                                               zorder=3), axlim_clip=True)
        axes.add_collection3d(Line3DCollection(segments, colors=[color], linewidths=1.6,
                                               zorder=4), axlim_clip=True)
        # The palm face is large next to the pads: thin and dashed, so the fingers stand out.
        axes.add_collection3d(Line3DCollection(palm, colors=[color + (0.7,)], linewidths=0.9,
                                               linestyles='dashed', zorder=4),
                              axlim_clip=True)
        outlines.append({'position': position, 'rotation': rotation, 'opening': opening,
                         'ranks': [rank], 'quality': quality, 'anchor': anchor,
                         'color': color})
        drawn = np.concatenate([segments.reshape(-1, 3), palm.reshape(-1, 3)])
        try:
            distance = float(_grasp_attr(grasp, 'pregrasp_distance'))
        except (AttributeError, KeyError):
            distance = float('nan')
        if np.isfinite(distance) and distance > 0.0:
            start = pregrasp_positions(position[None], rotation[None], distance)[0]
            axes.add_collection3d(Line3DCollection([[start, position]], colors=[color],
                                                   linewidths=1.0, linestyles='dotted',
                                                   zorder=4), axlim_clip=True)
        low = np.minimum(low, drawn.min(axis=0))
        high = np.maximum(high, drawn.max(axis=0))
        rows.append((color, text))
    labels = [(o['anchor'], '#' + '/'.join(str(r) for r in o['ranks']) + f' {o["quality"]:.3g}',
               o['color']) for o in outlines]

    # Equal scale on all axes: a cube around the object, with room for the fingers; palms
    # reaching farther are clipped at the box, so the object stays large in the picture.
    object_low, object_high = vertices.min(axis=0), vertices.max(axis=0)
    centre = 0.5 * (object_low + object_high)
    half = 0.5 * float((object_high - object_low).max())
    if grasps:
        reach = max(float(np.abs(low - centre).max()), float(np.abs(high - centre).max()))
        half = min(reach, _VIEW_MARGIN * half)
    half *= 1.02
    axes.set_xlim(centre[0] - half, centre[0] + half)
    axes.set_ylim(centre[1] - half, centre[1] + half)
    axes.set_zlim(centre[2] - half, centre[2] + half)
    axes.set_box_aspect((1.0, 1.0, 1.0))
    if support_plane is not None:
        _draw_plane(axes, np.asarray(getattr(support_plane, 'coefficients', support_plane),
                                     dtype=np.float64).reshape(4), centre, half)
    axes.set_xlabel('x (m)')
    axes.set_ylabel('y (m)')
    axes.set_zlabel('z (m)')
    axes.tick_params(labelsize=8)
    _place_labels(axes, labels)

    figure.text(0.02, 0.955, title, fontsize=18, fontweight='bold', va='center')
    if subtitle:
        figure.text(0.02, 0.91, subtitle, fontsize=11, va='center', color='0.25')

    # Side panel: surface legend, then the grasp table.
    y = 0.84
    figure.text(0.655, y, 'Surface type of each region', fontsize=12, fontweight='bold')
    y -= 0.045
    if not types_present:
        figure.text(0.655, y, '(no decomposition: plain mesh)', fontsize=10, color='0.3')
        y -= 0.04
    for surface_type, count in sorted(types_present.items()):
        figure.patches.append(patches.Rectangle(
            (0.655, y - 0.008), 0.022, 0.028, transform=figure.transFigure,
            facecolor=SURFACE_COLORS[surface_type], edgecolor='0.2', linewidth=0.5))
        plural = 'region' if count == 1 else 'regions'
        figure.text(0.685, y, f'{SURFACE_NAMES[surface_type]}  ({count} {plural})', fontsize=11)
        y -= 0.04
    y -= 0.03
    if planned:
        figure.text(0.655, y, 'Grasps drawn' if rows else 'No grasps found', fontsize=12,
                    fontweight='bold')
        y -= 0.045
    if rows:
        figure.text(0.655, y, f'{"rank":<4s}{"quality":>8s}{"opening":>10s}  surface',
                    fontsize=9, color='0.3', family='monospace')
        y -= 0.038
    for color, text in rows:
        figure.text(0.655, y, text, fontsize=9, color=color, family='monospace')
        y -= 0.038
    if note:
        figure.text(0.655, y, textwrap.fill(note, 48), fontsize=10, color='0.2', va='top')
        y -= 0.04 * (1 + len(textwrap.wrap(note, 48)))
    if rows:
        figure.text(0.655, y - 0.01,
                    'Filled: pads. Lines: fingers, approach axis.\n'
                    'Dashed: palm face. Dotted: approach from the pre-grasp pose.\n'
                    'Dark lines: region borders. Quality: the ranking metric.',
                    fontsize=9, color='0.3', va='top')
    return figure


def save_png(figure, path):
    """
    Write a figure to a PNG file atomically (a temporary file in the same directory, renamed).

    Parameters
    ----------
    figure : matplotlib.figure.Figure
        The figure to write.
    path : str or os.PathLike
        Destination; its directory is created when missing. On any error no file is left at
        ``path`` (an existing file there is kept unchanged).

    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = open_temporary(path)
    try:
        with os.fdopen(handle, 'wb') as stream:
            figure.savefig(stream, format='png', dpi=_DPI, facecolor='white')
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def render_png(path, vertices, faces, **options):
    """
    Render the mesh and grasps (see ``render_figure`` for ``options``) to a PNG file.

    Parameters
    ----------
    path : str or os.PathLike
        Destination PNG, written atomically.
    vertices : (n, 3) float64, metres
        Mesh vertices.
    faces : (m, 3) integer
        Triangles.
    options
        Keyword arguments of ``render_figure``.

    Returns
    -------
    pathlib.Path
        The written file.

    """
    figure = render_figure(vertices, faces, **options)
    save_png(figure, path)
    return pathlib.Path(path)
