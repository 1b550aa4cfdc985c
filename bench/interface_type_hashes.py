"""
Print the type hashes of installed interface packages as rmw reports them, as JSON.

For each message type of the given packages (the parts of their services and actions included:
requests, responses, events, goals, results, feedback) a publisher is created and
``get_publishers_info_by_topic`` reports the RIHS01 hash that the compiled type support hands to
the middleware. Two environments built differently (for example the set-up's Python-only build
and a full rosidl build) carry the same message types when the two outputs are equal:

    python bench/interface_type_hashes.py moveit_msgs grasping_msgs > a.json
"""

import importlib
import json
import sys

import rclpy
from rclpy.context import Context


def message_classes(package):
    """Yield (name, class) of every message type of a package's msg, srv and action modules."""
    for kind in ('msg', 'srv', 'action'):
        try:
            module = importlib.import_module(f'{package}.{kind}')
        except ImportError:
            continue
        for name in sorted(vars(module)):
            value = getattr(module, name)
            # Services and actions export their parts (X_Request, X_Goal, ...) as messages too.
            if isinstance(value, type) and hasattr(value, 'get_fields_and_field_types'):
                yield f'{package}/{kind}/{name}', value


def main(packages):
    """Print {type name: hash} of the packages' message types."""
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('type_hashes', context=context)
    hashes = {}
    try:
        for number, (name, cls) in enumerate(message_classes_of(packages)):
            topic = f'type_hash_{number}'
            publisher = node.create_publisher(cls, topic, 1)
            (info,) = node.get_publishers_info_by_topic(topic)
            hashes[name] = str(info.topic_type_hash)
            node.destroy_publisher(publisher)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    json.dump(hashes, sys.stdout, indent=1, sort_keys=True)
    print()
    print(f'{len(hashes)} types', file=sys.stderr)


def message_classes_of(packages):
    """Yield (name, class) of the message types of several packages."""
    for package in packages:
        yield from message_classes(package)


if __name__ == '__main__':
    main(sys.argv[1:] or ['octomap_msgs', 'object_recognition_msgs', 'moveit_msgs',
                          'grasping_msgs'])
