"""rclpy QoS profiles and message classes for the kinds and types named in ``topics``."""
import importlib

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from slosh_common.topics import QOS_KINDS


def qos_profile(kind):
    spec = QOS_KINDS[kind]
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec['depth'],
        reliability=(ReliabilityPolicy.RELIABLE if spec['reliable']
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec['transient_local']
                    else DurabilityPolicy.VOLATILE),
    )


def message_class(type_name):
    """'geometry_msgs/msg/WrenchStamped' -> the class."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def publisher(node, topic):
    return node.create_publisher(message_class(topic.type), topic.name, qos_profile(topic.qos))


def subscription(node, topic, callback):
    return node.create_subscription(message_class(topic.type), topic.name, callback,
                                    qos_profile(topic.qos))


def client(node, service):
    return node.create_client(message_class(service.type), service.name)


def service(node, service_spec, callback):
    return node.create_service(message_class(service_spec.type), service_spec.name, callback)
