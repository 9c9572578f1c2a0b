"""Parameters through rclpy's parameter services, as `ros2 param describe / set` use them:
every parameter has its table's descriptor; gains are settable and validated; the rest are
read-only (issue 11)."""
import time

import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor

from umm_observer.observer_node import PARAMETERS, ObserverNode


def call(ex, client, request, limit=10.0):
    assert client.wait_for_service(timeout_sec=limit)
    future = client.call_async(request)
    end = time.monotonic() + limit
    while not future.done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert future.done()
    return future.result()


def double(name, value):
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))


def test_describe_and_set_through_the_services():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=67)
    try:
        node = ObserverNode(context=ctx)
        peer = rclpy.create_node("param_client", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.add_node(peer)
        describe = peer.create_client(DescribeParameters, "/observer_node/describe_parameters")
        names = [p.name for p in PARAMETERS]
        res = call(ex, describe, DescribeParameters.Request(names=names))
        by = {d.name: d for d in res.descriptors}
        assert set(by) == set(names)
        for p in PARAMETERS:
            d = by[p.name]
            assert d.description == p.description and d.description
            assert d.read_only == p.read_only
        assert "> 0" in by["g_star"].additional_constraints
        assert "boundary_layer" in by["variant"].additional_constraints
        assert not by["K"].read_only and by["drives"].read_only

        setp = peer.create_client(SetParameters, "/observer_node/set_parameters")
        ok, bad, ro = call(ex, setp, SetParameters.Request(parameters=[double("K", 25.0)])).results[0], \
            call(ex, setp, SetParameters.Request(parameters=[double("g_star", -1.0)])).results[0], \
            call(ex, setp, SetParameters.Request(parameters=[double("detect_window", 0.2)])).results[0]
        assert ok.successful and node.observer.params.K == 25.0          # applied to the running core
        assert not bad.successful and "g_star: must be > 0" in bad.reason
        assert node.observer.params.g_star == 7000.0
        assert not ro.successful and node.detector.params.window == 0.1  # read-only: refused by rclpy
        node.destroy_node()
        peer.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
