"""What the driver's lifecycle transitions and services do to the drives, in which order.

Each function is one sequence of :class:`~.drive_master.DriveMaster`'s public requests,
blocking, for the driver node to call (and to test without rclpy):

==================  ================================================================
node                sequence
==================  ================================================================
activate            :func:`activate`: start the cycle, enable; on failure quick stop,
                    :data:`QUICK_STOP_TICKS` tick periods, stop the cycle
deactivate          :func:`deactivate`: brake to rest, disable, stop the cycle; on
                    failure quick stop, :data:`QUICK_STOP_TICKS` tick periods, stop
                    the cycle
cleanup             :func:`shut_down`: stop the cycle thread, close the master
error               :func:`shut_down` with ``quick_stop``: first the quick stop for
                    :data:`QUICK_STOP_TICKS` tick periods
shutdown, destroy   :func:`shut_down` with ``graceful``: first :func:`stop_gracefully`
                    (brake, disable; on failure quick stop for
                    :data:`SHUTDOWN_QUICK_STOP_TIME`)
``driver/init``     :func:`restart_drives`: start-up again, re-enable if the cycle ran
==================  ================================================================

``driver/halt`` and ``driver/recover`` are :meth:`~.drive_master.DriveMaster.halt` and
:meth:`~.drive_master.DriveMaster.recover` themselves. Every failure is a
:class:`~.status.MasterError`, raised once the sequence's fallback is done, so the
caller only reports it.
"""

from __future__ import annotations

import time

from spheroplat_ros.core.driver.drive_master import CycleRunner, DriveMaster
from spheroplat_ros.core.driver.status import MasterError

#: Tick periods a sequence that quick-stops the drives waits before it stops the cycle:
#: the cycle thread sends the quick stop in them. Without them a drive that was moving
#: would stop dead on its last target (seen: the yaw drive faulted with a following
#: error, 0x8611) instead of ramping down, and one that was holding stays powered.
QUICK_STOP_TICKS = 5
#: Time (s) a failed graceful stop (:func:`stop_gracefully`) sends the quick stop for, a
#: few cycles, before the cycle stops.
SHUTDOWN_QUICK_STOP_TIME = 0.2


def quick_stop(master: DriveMaster) -> None:
    """Quick stop of both drives, then :data:`QUICK_STOP_TICKS` tick periods to send it.

    ``halt`` (latched as ``halt requested`` until ``recover``); the caller stops the
    cycle afterwards. Needs the cycle thread running.
    """
    master.halt()
    time.sleep(QUICK_STOP_TICKS * master.config.tick_period)


def activate(master: DriveMaster, timeout: float | None = None) -> None:
    """Start the cycle and enable both drives; if that fails, quick-stop them.

    The driver's *activate*; needs the cycle thread (:class:`~.drive_master.CycleRunner`)
    running. In order:

    1. start the SYNC/RPDO cycle (``start_cycle``; the drives stay disabled);
    2. walk both drives to operation enabled (``enable``: controlwords 0x06, 0x07, 0x0F,
       each confirmed by a newer TPDO1), within ``timeout`` s (default
       ``startup_timeout``, 5 s); a latched fault (a drive outside its range among them)
       fails it at once.

    If either fails: :func:`quick_stop` (latched as ``halt requested`` until ``recover``,
    :data:`QUICK_STOP_TICKS` tick periods for the cycle thread to send it), then the
    cycle stops, so that nothing enables the drives before the next activation; then the
    :class:`~.status.MasterError`.
    """
    try:
        master.start_cycle()
        master.enable(timeout)
    except MasterError:
        quick_stop(master)
        master.stop_cycle()  # inactive: nothing may enable the drives now
        raise


def deactivate(master: DriveMaster, timeout: float | None = None) -> None:
    """Brake both joints to rest, disable both drives, stop the cycle.

    The driver's *deactivate*. In order:

    1. brake: setpoints are no longer followed, each joint's limiter ramps its velocity
       to zero from where it is, within its acceleration limit (phase ``stopping``);
    2. disable: controlwords towards switch on disabled, targets where the drives stand
       (``disabling``), until both drives show it (``configured``); 1 and 2 within
       ``timeout`` s (default ``startup_timeout``, 5 s);
    3. stop the SYNC/RPDO cycle (the kernel's SYNC too). The cycle thread's tick goes
       on: the master's heartbeat and the communication supervision.

    If 1 or 2 fails: :func:`quick_stop` (latched; :data:`QUICK_STOP_TICKS` tick periods
    of cycles send it), then 3, then the :class:`~.status.MasterError`.
    """
    try:
        master.disable(timeout)
    except MasterError:
        quick_stop(master)
        raise
    finally:
        master.stop_cycle()


def stop_gracefully(master: DriveMaster, runner: CycleRunner | None = None) -> None:
    """Brake both joints to rest and disable both drives, on a running cycle.

    For the end of the driver, when the drives may be enabled and nothing else may run
    the cycle any more: ``runner`` is the cycle thread if there is one; without it, a
    temporary :class:`~.drive_master.CycleRunner` runs the cycles of the stop and is
    stopped after. Brakes and disables as :func:`deactivate` does (within
    ``startup_timeout``, 5 s); if that fails: quick stop of both (``halt``, latched) and
    :data:`SHUTDOWN_QUICK_STOP_TIME` (0.2 s) of cycles to send it, then the
    :class:`~.status.MasterError`. The cycle itself goes on (:func:`shut_down` stops it).
    """
    temporary = CycleRunner(master).start() if runner is None else None
    try:
        master.disable()
    except MasterError:
        master.halt()
        time.sleep(SHUTDOWN_QUICK_STOP_TIME)  # a few cycles of quick stop commands
        raise
    finally:
        if temporary is not None:
            temporary.stop()


def shut_down(
    master: DriveMaster,
    runner: CycleRunner | None = None,
    graceful: bool = False,
    quick_stop_first: bool = False,
) -> None:
    """Leave the drives safe and stop every thread of the master.

    The driver's *cleanup*, *shutdown*, error handling and destruction. In order:

    1. only if the cycle runs (the drives may be enabled): with ``graceful``,
       :func:`stop_gracefully` on ``runner`` (brake, disable; quick stop if that fails);
       with ``quick_stop_first`` (the lifecycle's *error*), :func:`quick_stop`;
    2. stop ``runner``, the cycle thread: no SYNC, RPDO or heartbeat from it any more;
    3. ``close``: the cycle (the kernel's SYNC too) and the receive thread stop.

    Without 1, drives that were cycling hold their last target until their heartbeat
    consumer (0x1016, 3 x ``master_heartbeat_period``) stops them. 2 and 3 happen
    whatever 1 raised; its :class:`~.status.MasterError` is raised after them. The bus
    stays the caller's to shut down.
    """
    try:
        if graceful and master.cycling:
            stop_gracefully(master, runner)
        elif quick_stop_first and master.cycling:
            quick_stop(master)
    finally:
        if runner is not None:
            runner.stop()
        master.close()


def restart_drives(master: DriveMaster, timeout: float | None = None) -> bool:
    """Run the start-up again, and re-enable the drives if the cycle ran.

    The driver's *init* service, for drives that are not enabled (an NMT reset of a
    powered drive faults it, 0x6007). In order: stop the cycle; ``start_up`` (NMT reset
    communication, boot-up, SDO configuration, NMT start, within ``startup_timeout``);
    only if the cycle ran before (an active driver), start it again and ``enable``
    (within ``timeout`` s). Returns whether it enabled; raises the
    :class:`~.status.MasterError` of the step that failed.
    """
    cycling = master.cycling
    master.stop_cycle()
    master.start_up()
    if cycling:
        master.start_cycle()
        master.enable(timeout)
    return cycling
