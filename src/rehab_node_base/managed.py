"""The standard ROS 2 node lifecycle (rclpy.lifecycle) for rehab nodes.

A node fills in hooks; the transitions (served on ``~/change_state`` and
``~/get_state``, as ``ros2 lifecycle set`` and nav2's lifecycle manager use them)
call them:

* configure: parameters validated, publishers and subscriptions created;
* activate: run (time starts at the plant's activation);
* deactivate: output stops (the controller sends no more commands, the plant holds
  the arm: the category-1 stop of docs/guides/safety.md);
* cleanup: everything configure created is destroyed (back to unconfigured);
* shutdown: the run's results are written and the process ends.

An exception in a hook is no silent ERROR (rclpy swallows it): a parameter error is
reported as the process's exit protocol reports it (exit 2, naming the node and the
key), anything else with its traceback (exit 3).
"""
from __future__ import annotations

import gc
import sys
import traceback

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from rehab_config.errors import ConfigError
from rehab_msgs_py.errors import RehabError
from rehab_node_base.exit_protocol import EXIT_CONFIG, EXIT_CRASH, EXIT_OK

__all__ = ['ActivationRefused', 'ManagedNode']

SUCCESS, FAILURE, ERROR = (TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE,
                           TransitionCallbackReturn.ERROR)


class ActivationRefused(RuntimeError):
    """A transition a node refuses (named in its log; the state stays)."""


class ManagedNode(LifecycleNode):
    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        self.finished = False        # the process ends once a node of it is finished
        self.exit_code = EXIT_OK
        self.configured = False
        self._results_written = False
        self._before: set[int] = set()
        self._answer_every_transition_request()

    def _answer_every_transition_request(self) -> None:
        """rclpy raises inside the service for a transition the state has not (activate
        while unconfigured): no answer reaches the caller.  So it is answered: refused
        (success false), named in the log."""
        service = self._service_change_state
        callback = service.callback

        def answer(request, response):
            try:
                return callback(request, response)
            except Exception as err:  # noqa: BLE001 - an impossible transition
                self.get_logger().warning(
                    f'transition {request.transition.id} {request.transition.label!r} '
                    f'refused in state {self._state_machine.current_state[1]!r}: {err}')
                response.success = False
                return response
        service.callback = answer

    # ----------------------------------------------------------------- hooks
    def configure(self) -> None:
        """Validate parameters, create publishers and subscriptions."""

    def activate(self) -> None:
        """Start running; raise ActivationRefused to refuse (the state stays)."""

    def deactivate(self) -> None:
        """Stop output."""

    def cleanup(self) -> None:
        """Release what configure made besides this node's own entities."""

    def write_results(self) -> None:
        """Write the run's log (once, at the end of the run)."""

    # ------------------------------------------------------------ transitions
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._before = {id(e) for e in self._entities()}
        self._results_written = False
        result = self._call(self._configure, 'configure')
        if result is not SUCCESS:
            self.configured = False
            self._destroy_created()
        return result

    def _configure(self) -> None:
        self.configure()
        self.configured = True

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        # real-time habit (as run_nodes at start): what configure built is frozen out
        # of the cyclic GC before the loop runs; the per-tick code allocates no cycles
        gc.collect()
        gc.freeze()
        result = self._call(self.activate, 'activate')
        return super().on_activate(state) if result is SUCCESS else result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = self._call(self.deactivate, 'deactivate')
        return super().on_deactivate(state) if result is SUCCESS else result

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = self._call(self.cleanup, 'cleanup')
        self._destroy_created()
        self.configured = False
        return result

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.end_run()
        self.finished = True
        return SUCCESS

    def end_run(self) -> None:
        """The results, once, if configured: at the shutdown transition or when the
        process ends (signal, the plant's end of run)."""
        if self.configured and not self._results_written:
            self._results_written = True
            self.write_results()

    def _call(self, hook, what: str) -> TransitionCallbackReturn:
        try:
            hook()
        except (ConfigError, RehabError) as err:
            print(f'error: [{self.get_name()}] invalid parameter: {err}', file=sys.stderr,
                  flush=True)
            self.exit_code, self.finished = EXIT_CONFIG, True
            return FAILURE
        except ActivationRefused as err:
            self.get_logger().error(f'{what} refused: {err}')
            return FAILURE
        except Exception as err:
            print(f'error: [{self.get_name()}] {what} crashed: {type(err).__name__}: {err}',
                  file=sys.stderr)
            traceback.print_exc()
            self.exit_code, self.finished = EXIT_CRASH, True
            return ERROR
        return SUCCESS

    def _entities(self) -> list:
        return [*self.publishers, *self.subscriptions, *self.timers, *self.services,
                *self.clients]

    def _destroy_created(self) -> None:
        """Destroy every entity created since configure began."""
        for entity in self._entities():
            if id(entity) in self._before:
                continue
            for kind, destroy in (('publishers', self.destroy_publisher),
                                  ('subscriptions', self.destroy_subscription),
                                  ('timers', self.destroy_timer),
                                  ('services', self.destroy_service),
                                  ('clients', self.destroy_client)):
                if entity in getattr(self, kind):
                    destroy(entity)
                    break
