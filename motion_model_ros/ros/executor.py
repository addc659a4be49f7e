"""
The node's executor: rclpy's single-threaded executor without its wake-ups for itself.

rclpy's ``Executor._make_handler`` triggers the executor's own guard condition twice around
every callback it runs, so that other threads of a multi-threaded executor may wait on the
entity again. With one thread the handler has finished before the next wait set is built, so
the triggers only make the next wait return at once with nothing to do: one whole wait set
built, waited on and scanned in Python for nothing, per message. With the node's 30-odd
entities (lifecycle and parameter services, four subscriptions and their events, timers) that
was about a third of the node's CPU per odometry message at small clouds
(``benchmarks/bench_node_path.py``).

:class:`SingleThreadExecutor` runs the same handler (the callback group's
``beginning_execution`` / ``ending_execution``, the work tracker, the task list) without the
triggers. If this rclpy's executor does not have the hooks it overrides (another rclpy
version), :func:`make_executor` returns rclpy's own ``SingleThreadedExecutor``.
"""

import inspect
from typing import Any, Callable, Optional

from rclpy.executors import SingleThreadedExecutor
from rclpy.task import Task


class SingleThreadExecutor(SingleThreadedExecutor):
    """``SingleThreadedExecutor`` whose handlers do not wake the executor itself."""

    def _make_handler(self, entity: Any, node: Any,
                      take_from_wait_list: Callable[[Any], Any]) -> Task:
        entity._executor_event = True  # not in the next wait set until it has run

        async def handler(entity: Any, is_shutdown: bool, work_tracker: Any) -> None:
            if is_shutdown or not entity.callback_group.beginning_execution(entity):
                entity._executor_event = False
                return
            with work_tracker:
                call_coroutine = take_from_wait_list(entity)
                entity._executor_event = False
                try:
                    if call_coroutine is not None:
                        await call_coroutine()
                finally:
                    entity.callback_group.ending_execution(entity)

        task = Task(handler, (entity, self._is_shutdown, self._work_tracker), executor=self)
        with self._tasks_lock:
            self._tasks.append((task, entity, node))
        return task


def make_executor(context: Optional[Any] = None) -> SingleThreadedExecutor:
    """Return a :class:`SingleThreadExecutor`, or rclpy's own if its hooks are not these."""
    hook = getattr(SingleThreadedExecutor, '_make_handler', None)
    if callable(hook) and list(inspect.signature(hook).parameters) == _HOOK_PARAMETERS:
        executor = SingleThreadExecutor(context=context)
        if all(hasattr(executor, name) for name in _STATE):
            return executor
        executor.shutdown()
    return SingleThreadedExecutor(context=context)


#: The hook's signature and the executor state the handler uses, as in rclpy 7 (Jazzy).
_HOOK_PARAMETERS = ['self', 'entity', 'node', 'take_from_wait_list']
_STATE = ('_is_shutdown', '_work_tracker', '_tasks', '_tasks_lock')
