"""The rclpy internals the node relies on for its 800 Hz IMU path, each with its fallback.

This is the only module using rclpy API that is not public:

- `MessageTaker`: takes the next queued message of a subscription through its handle
  (``handle.take_message``, as rclpy's executor does), so one callback can work off the messages
  queued behind it; on any failure it disables itself for good (the executor then delivers
  every message through the callback);
- `spin`: waits on a wait set holding only the IMU subscription and a SIGINT guard condition
  (``_rclpy.WaitSet``, `SignalHandlerGuardCondition`) and runs the full executor only every
  `HOUSEKEEPING_PERIOD_S`; on any failure it falls back to ``executor.spin()``.

rclpy's executor rebuilds its wait set from every entity of the node at each wake-up (nine
services, a timer, guard conditions), which at 800 messages/s costs more CPU than the
navigation: hence this path.
"""

from __future__ import annotations

import gc
import time

#: Longest wait of `spin`'s IMU-only loop before the full executor looks at services, timers and
#: parameter requests (s); they are answered at most this late.
HOUSEKEEPING_PERIOD_S = 0.02
#: Longest time one housekeeping round keeps running ready callbacks (s).
HOUSEKEEPING_BUDGET_S = 0.005


class MessageTaker:
    """``take()`` -> the next queued (message, message info dict) of ``subscription`` or None.
    ``enabled`` turns False for good at the first failure (logged once through ``log``)."""

    def __init__(self, subscription, log):
        self.subscription = subscription
        self.enabled = True
        self._log = log

    def take(self):
        if not self.enabled:
            return None
        sub = self.subscription
        try:
            with sub.handle:
                return sub.handle.take_message(sub.msg_type, sub.raw)
        except Exception as exc:  # noqa: BLE001 - an rclpy without this internal API
            self.enabled = False
            self._log(f'queued-message draining disabled ({exc!r})')
            return None


def spin(node, subscription, drain, taker: MessageTaker) -> None:
    """Spin ``node`` until shutdown; when ``subscription`` has data, call ``drain()`` (which
    takes the queued messages through ``taker`` and returns how many). Every
    `HOUSEKEEPING_PERIOD_S` a single-threaded executor runs whatever else is ready (services,
    timers, parameter requests) for at most `HOUSEKEEPING_BUDGET_S`. Should any internal call
    fail, the node logs it once and ``executor.spin()`` takes over."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.signals import SignalHandlerGuardCondition

    log = node.get_logger().info
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    # Everything built so far (modules, message classes, the node) lives as long as the
    # process: keep it out of the cyclic collector's full passes, which otherwise stall the IMU
    # loop for tens of milliseconds now and then.
    gc.freeze()
    context = node.context
    period_ns = int(HOUSEKEEPING_PERIOD_S * 1e9)
    budget_ns = int(HOUSEKEEPING_BUDGET_S * 1e9)
    sigint = None
    try:
        try:
            sigint = SignalHandlerGuardCondition(context)
            wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, context.handle)
        except Exception as exc:  # noqa: BLE001 - an rclpy without these internals
            log(f'IMU fast path unavailable ({exc!r}); using the executor')
            executor.spin()
            return
        next_housekeeping = time.monotonic_ns()
        while context.ok():
            now = time.monotonic_ns()
            if now >= next_housekeeping:
                _run_ready_callbacks(executor, now + budget_ns)
                next_housekeeping = time.monotonic_ns() + period_ns
                continue
            try:
                with subscription.handle, sigint.handle, context.handle:
                    wait_set.clear_entities()
                    wait_set.add_subscription(subscription.handle)
                    wait_set.add_guard_condition(sigint.handle)
                    wait_set.wait(next_housekeeping - now)
                    ready = bool(wait_set.get_ready_entities('subscription'))
            except Exception as exc:  # noqa: BLE001
                if not context.ok():
                    break
                log(f'IMU fast path failed ({exc!r}); using the executor')
                executor.spin()
                return
            if ready and not drain() and not taker.enabled:
                log('IMU fast path cannot take messages; using the executor')
                executor.spin()
                return
    finally:
        if sigint is not None:
            sigint.destroy()
        executor.shutdown(timeout_sec=0.0)


def _run_ready_callbacks(executor, deadline_ns: int) -> None:
    """Execute the executor's ready callbacks without waiting, until none is left or the
    deadline (time.monotonic_ns) passes; the steps of rclpy's ``spin_once``, repeated."""
    from rclpy.executors import ConditionReachedException, ShutdownException, TimeoutException
    while True:
        try:
            handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=0.0)
        except (TimeoutException, ShutdownException, ConditionReachedException):
            return
        handler()
        if handler.exception() is not None:
            raise handler.exception()
        if time.monotonic_ns() >= deadline_ns:
            return
