"""``quadgrasp demo``: the real ``grasp_planner`` node in-process, a real client, a picture."""

import math
import sys
import time

from quadgrasp_ros.cli_io import check_writable, CliError
from quadgrasp_ros.cli_io import grasp_table, load_gripper_option, Outputs, plural
from quadgrasp_ros.cli_io import Progress, progress_enabled
from quadgrasp_ros.cli_parser import EXIT_ERROR, EXIT_NO_GRASP, EXIT_OK
from quadgrasp_ros.cli_plan import render_decomposition

# When this module was imported: the demo's wall time counts from here (imports included).
_IMPORTED = time.monotonic()

# RESULT_* codes of PlanGrasps.srv that mean "planned, but no grasp" (exit status 3).
PLAN_NO_SURFACE, PLAN_NO_GRASP = 5, 6


def _demo_grasps(arrays):
    """Return drawable grasp records from ``msg_adapters.responses.response_arrays``."""
    grasps = []
    for index in range(len(arrays['qualities'])):
        grasps.append({
            'rank': index + 1,
            'position': arrays['positions'][index],
            'rotation': arrays['rotations'][index],
            'quaternion': arrays['quaternions'][index],
            'quality': float(arrays['qualities'][index]),
            'opening_width': float(arrays['opening_widths'][index]),
            'surface_id': int(arrays['surface_ids'][index]),
            'surface_type': int(arrays['surface_types'][index]),
        })
    return grasps


def _call_node(vertices, faces, args, progress):
    """
    Start the node in-process, publish the mesh, call the service; return what came back.

    Returns ``(response, gripper, graspable, seconds)``: the PlanGrasps response, the node's
    gripper, the object the node prepared (None when it failed) and the wall time from
    starting ROS to the answer.
    """
    try:
        from msg_adapters.meshes import mesh_msg
        from msg_adapters.services import plan_request
        from quadgrasp_interfaces.srv import PlanGrasps
        from quadgrasp_ros.grasp_planner import GraspPlannerNode
        import rclpy
        from rclpy.executors import MultiThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.qos import DurabilityPolicy
        from rclpy.qos import QoSProfile
        from rclpy.qos import ReliabilityPolicy
        from shape_msgs.msg import Mesh
    except ImportError as error:
        raise CliError(f'the demo needs ROS 2 Jazzy (rclpy) and the built quadgrasp_interfaces '
                       f'package (scripts/setup.sh): {error}') from error
    start = time.monotonic()
    deadline = start + args.timeout
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    node = client_node = executor = None
    try:
        overrides = [Parameter('gripper', value=args.gripper)] if args.gripper else []
        progress.stage('starting the grasp_planner node')
        try:
            node = GraspPlannerNode(context=context, parameter_overrides=overrides)
        except Exception as error:  # a bad gripper parameter is rejected here
            raise CliError(f'the node did not start: {error}') from error
        client_node = rclpy.create_node('quadgrasp_demo', context=context)
        executor = MultiThreadedExecutor(num_threads=4, context=context)
        executor.add_node(node)
        executor.add_node(client_node)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        publisher = client_node.create_publisher(
            Mesh, node.get_parameter('mesh_topic').value, latched)
        client = client_node.create_client(PlanGrasps, node.get_parameter('service_name').value)
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise CliError('the plan_grasps service did not come up; raise --timeout')
            executor.spin_once(timeout_sec=0.05)
        progress.advance()
        progress.stage(f'publishing {args.object} on {publisher.topic_name}')
        publisher.publish(mesh_msg(vertices, faces))
        progress.advance()
        progress.stage(f'calling {client.srv_name}')
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                raise CliError(f'no answer from plan_grasps within {args.timeout:g} s; raise '
                               f'--timeout')
            # No inline mesh: the node plans on the last mesh received on its topic.
            # The built-in objects stand on a table at their lowest point: the support plane.
            request = plan_request(max_grasps=args.top, timeout=remaining,
                                   support_plane=_table(vertices))
            future = client.call_async(request)
            executor.spin_until_future_complete(future, timeout_sec=remaining)
            if not future.done():
                raise CliError(f'no answer from plan_grasps within {args.timeout:g} s; raise '
                               f'--timeout')
            response = future.result()
            if response.result_code != PlanGrasps.Response.RESULT_NO_MESH:
                break
            # The mesh is still in flight on the topic: let it arrive and ask again.
            executor.spin_once(timeout_sec=0.1)
        progress.advance()
        gripper = node.settings.gripper
        return response, gripper, node.prepared_object(vertices, faces), time.monotonic() - start
    finally:
        if executor is not None:
            executor.shutdown()
        for item in (client_node, node):
            if item is not None:
                item.destroy_node()
        rclpy.try_shutdown(context=context)


def _table(vertices):
    """Return (a, b, c, d) of the horizontal plane through the lowest vertex, normal +z."""
    return (0.0, 0.0, 1.0, -float(vertices[:, 2].min()))


def cmd_demo(args):
    """Run ``quadgrasp demo``; return the exit status."""
    from quadgrasp_core.presentation import shapes
    from quadgrasp_core.serving.records import surface_name
    if args.object not in shapes.BUILTIN_OBJECTS:
        raise CliError(f'--object {args.object}: not a built-in object '
                       f'(built-in: {", ".join(shapes.BUILTIN_OBJECTS)})')
    if args.top < 1:
        raise CliError(f'--top must be >= 1, got {args.top}')
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise CliError(f'--timeout must be a finite number of seconds > 0, got {args.timeout}')
    if args.gripper:
        load_gripper_option(args.gripper)  # fail before starting ROS
    check_writable(args.png)
    vertices, faces = shapes.builtin_object(args.object)
    progress = Progress(5, progress_enabled(args))
    try:
        response, gripper, graspable, service_seconds = _call_node(vertices, faces, args,
                                                                   progress)
        from msg_adapters.responses import response_arrays
        from msg_adapters.responses import RESULT_NAMES
        arrays = response_arrays(response)
        grasps = _demo_grasps(arrays)
        # The picture's colours: the decomposition the node made (the same process), so the
        # object is decomposed once.
        progress.stage('rendering')
        if graspable is None:
            raise CliError(f'the node has no prepared object of {args.object}: '
                           f'{response.message}')
        decomposition = graspable.decomposition
        subtitle = (f'ROS 2 demo: grasp_planner node, {len(faces)} faces, '
                    f'{plural(response.surfaces_found, "region")}, '
                    f'{plural(len(grasps), "grasp")} for '
                    f'{gripper.name}; node time {response.time_total:.2f} s')
        figure = render_decomposition(decomposition, grasps, gripper,
                                      title=f'{args.object}: top grasps', subtitle=subtitle,
                                      max_grasps=min(args.top, 5),
                                      note='' if grasps else response.message,
                                      support_plane=_table(vertices))
        outputs = Outputs()
        outputs.add_figure(args.png, figure)
        outputs.commit()
        progress.advance()
    finally:
        progress.close()
    code = RESULT_NAMES.get(response.result_code, str(response.result_code))
    print(f'{args.object}: {code}: {response.message}')
    if grasps:
        rows = [(g['rank'], g['quality'], g['opening_width'], surface_name(g['surface_type']),
                 g['surface_id'], g['position'], g['quaternion']) for g in grasps]
        sys.stdout.write(grasp_table(rows))
        areas, e_n = arrays['contact_areas'], arrays['eccentricities']
        print('contacts (pad -y, pad +y): ' + '; '.join(
            f'#{i + 1} area {areas[i, 0] * 1e6:.0f}/{areas[i, 1] * 1e6:.0f} mm2 e_n '
            f'{e_n[i, 0] * 1000:.2f}/{e_n[i, 1] * 1000:.2f} mm' for i in range(len(grasps))))
    print(f'node: decomposition {response.time_decomposition:.2f} s, postures '
          f'{response.time_postures:.2f} s, quality {response.time_quality:.2f} s, total '
          f'{response.time_total:.2f} s; service call {service_seconds:.2f} s')
    print(f'wrote {args.png}')
    print(f'demo wall time {time.monotonic() - _IMPORTED:.1f} s (from start-up to the picture)')
    if not response.success:
        if response.result_code in (PLAN_NO_SURFACE, PLAN_NO_GRASP):
            return EXIT_NO_GRASP
        return EXIT_ERROR
    return EXIT_OK
