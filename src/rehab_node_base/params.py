"""A node's parameters: the stack config and the ``runtime.*`` options, validated
once at configuration (rehab_config.schema), and refused when changed afterwards."""
from __future__ import annotations

from typing import NamedTuple

from rcl_interfaces.msg import SetParametersResult

from rehab_config.schema import (
    RuntimeParams,
    StackConfig,
    config_from_node_parameters,
    runtime_params,
)
from rehab_node_base.counters import ThrottledLog

__all__ = ['NodeParams', 'guard_parameter_services', 'load_params', 'refusal']

RUNTIME_PREFIX = 'runtime.'
_SERVICES = ('describe_parameters', 'get_parameters', 'get_parameter_types',
             'list_parameters', 'set_parameters', 'set_parameters_atomically')


class NodeParams(NamedTuple):
    cfg: StackConfig
    runtime: dict          # runtime.* keys, prefix removed, as given
    rt: RuntimeParams      # the same, validated


def load_params(node, name: str) -> NodeParams:
    """Every parameter the node was given (declared from the overrides), validated;
    raises ConfigError naming the key."""
    flat = {n: p.value for n, p in node.get_parameters_by_prefix('').items()}
    runtime = {k[len(RUNTIME_PREFIX):]: v for k, v in flat.items()
               if k.startswith(RUNTIME_PREFIX)}
    stack = {k: v for k, v in flat.items() if not k.startswith(RUNTIME_PREFIX)}
    return NodeParams(config_from_node_parameters(name, stack), runtime,
                      runtime_params(runtime))


def refusal(names: list[str]) -> str:
    """Why a parameter change is refused: parameters are read at configuration only,
    and safety limits never change live."""
    safety = [n for n in names if n.startswith('safety.')]
    if 'use_sim_time' in names:
        return ('refused: use_sim_time is fixed by the run\'s clock (runtime.clock); '
                'switching clocks mid-run would break the watchdogs and the pairing')
    if safety:
        return (f'refused: {safety[0]} is a safety limit and cannot be changed at '
                f'runtime; restart the node with a new parameter file')
    return (f'refused: {names[0]} is read at start-up only; restart the node '
            f'with a new parameter file')


def refuse_changes(node, count) -> None:
    """Every later set-parameters request is refused with its reason, and counted."""
    def on_set(parameters):
        names = [p.name for p in parameters]
        if not names:
            return SetParametersResult(successful=True)
        reason = refusal(names)
        node.get_logger().warning(reason)
        count('parameter_changes_refused')
        return SetParametersResult(successful=False, reason=reason)
    node.add_on_set_parameters_callback(on_set)


def guard_parameter_services(node, count) -> None:
    """Every parameter request gets an answer, never a crash.

    rclpy converts a request before any callback of ours runs, and a malformed one
    (``ParameterValue.type = 200``) raises ValueError inside the executor, which ends
    the node.  So each parameter service's callback is wrapped: an exception becomes a
    refusal with the reason (set) or an empty answer (get, list, ...), and is counted.
    """
    log = ThrottledLog(node.get_logger())   # not throttle_duration_sec: 0.6 ms a call

    def guarded(callback, service_name):
        def answer(request, response):
            try:
                return callback(request, response)
            except Exception as err:  # noqa: BLE001 - any malformed request
                reason = f'refused: malformed request: {type(err).__name__}: {err}'
                count('parameter_requests_malformed')
                log(f'malformed {service_name}', f'{service_name}: {reason}')
                if hasattr(response, 'results'):          # SetParameters
                    response.results = [SetParametersResult(successful=False, reason=reason)
                                        for _ in request.parameters]
                elif hasattr(response, 'result'):         # SetParametersAtomically
                    response.result = SetParametersResult(successful=False, reason=reason)
                return response
        return answer

    for service in node.services:
        if service.srv_name.rsplit('/', 1)[-1] in _SERVICES:
            service.callback = guarded(service.callback, service.srv_name)
