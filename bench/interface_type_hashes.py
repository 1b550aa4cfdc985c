"""
Print the type hashes of installed interface packages as rmw reports them, as JSON.

For each message type of the given packages (the parts of their services and actions included:
requests, responses, events, goals, results, feedback) a publisher is created and
``get_publishers_info_by_topic`` reports the RIHS01 hash that the compiled type support hands to
the middleware. Two environments built differently (for example the set-up's Python-only build
and a full rosidl build) carry the same message types when the two outputs are equal; with
``--compare`` every type of this environment is looked up in another's output (the subset of the
set-up against the whole packages: each type it has must have the same hash there):

    python bench/interface_type_hashes.py moveit_msgs grasping_msgs > full.json
    python bench/interface_type_hashes.py --compare full.json moveit_msgs grasping_msgs
"""

import argparse
import importlib
import json
import sys

import rclpy
from rclpy.context import Context

PACKAGES = ['octomap_msgs', 'object_recognition_msgs', 'moveit_msgs', 'grasping_msgs']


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


def type_hashes(packages):
    """Return {type name: RIHS01 hash} of the packages' message types."""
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
    return hashes


def compare(hashes, reference):
    """Return lines on the types of ``hashes`` missing from or different in ``reference``."""
    lines = []
    for name, value in sorted(hashes.items()):
        if name not in reference:
            lines.append(f'{name}: not in the reference')
        elif reference[name] != value:
            lines.append(f'{name}: {value} here, {reference[name]} in the reference')
    return lines


def main(argv=None):
    """Print the hashes as JSON, or compare them with a reference output."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--compare', type=argparse.FileType('r'), metavar='REFERENCE.json',
                        help='output of this script in another environment')
    parser.add_argument('packages', nargs='*', default=PACKAGES)
    args = parser.parse_args(argv)
    hashes = type_hashes(args.packages)
    if args.compare is None:
        json.dump(hashes, sys.stdout, indent=1, sort_keys=True)
        print()
        print(f'{len(hashes)} types', file=sys.stderr)
        return 0
    reference = json.load(args.compare)
    differences = compare(hashes, reference)
    print('\n'.join(differences) if differences else
          f'all {len(hashes)} types here have the hash of the reference '
          f'({len(reference)} types in the reference)')
    return 1 if differences else 0


def message_classes_of(packages):
    """Yield (name, class) of the message types of several packages."""
    for package in packages:
        yield from message_classes(package)


if __name__ == '__main__':
    sys.exit(main())
