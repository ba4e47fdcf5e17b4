"""Each supervision rule on its own: it fires on its cause and stays quiet otherwise."""

import pytest

from spheroplat_ros.core.can.canopen_ids import NmtState
from spheroplat_ros.core.can.pdo import Emcy
from spheroplat_ros.core.driver.supervision import (
    CAN_ERR_BUSOFF,
    CAN_ERR_CRTL,
    CAN_ERR_CRTL_RX_PASSIVE,
    COMMUNICATION_RULES,
    CYCLE_RULES,
    MOTION_RULES,
    RULES,
    BusObservation,
    DriveObservation,
    FaultCause,
    SupervisionContext,
    bus_error_from_frame,
    evaluate,
)

OPERATION_ENABLED = 0x1637
QUICK_STOP_ACTIVE = 0x0217
FAULT = 0x0218


def healthy(name='yaw', node_id=1, **changes):
    drive = DriveObservation(
        name,
        node_id,
        nmt_state=NmtState.OPERATIONAL,
        last_heartbeat=10.0,
        statusword=OPERATION_ENABLED,
        position_counts=0,
        last_tpdo=10.0,
        following_error_window_counts=1000,
        position_range_counts=(-5000, 5000),
    )
    for key, value in changes.items():
        setattr(drive, key, value)
    return drive


def context(*drives, bus=None, now=10.05, armed=MOTION_RULES):
    return SupervisionContext(
        now=now,
        drives=drives or (healthy(),),
        bus=bus or BusObservation(),
        armed=frozenset(armed),
        heartbeat_timeout=0.3,
        tpdo_missing_cycles=3,
        sync_timeout=0.05,
    )


def causes(ctx):
    return [(f.cause, f.drive) for f in evaluate(ctx)]


def test_all_is_well_fires_nothing():
    assert evaluate(context(healthy(), healthy('crank', 2))) == []


def test_every_cause_but_halt_has_a_rule():
    assert set(RULES) == set(FaultCause) - {FaultCause.HALT_REQUESTED}
    assert COMMUNICATION_RULES < CYCLE_RULES < MOTION_RULES == frozenset(RULES)


def test_heartbeat_lost_after_the_timeout_only():
    drive = healthy(last_heartbeat=10.0)
    assert causes(context(drive, now=10.29)) == []
    assert causes(context(drive, now=10.31)) == [(FaultCause.HEARTBEAT_LOST, 'yaw')]


def test_heartbeat_never_seen_is_left_to_start_up():
    assert causes(context(healthy(last_heartbeat=None), now=99.0)) == []


@pytest.mark.parametrize('state', [NmtState.PRE_OPERATIONAL, NmtState.STOPPED, NmtState.BOOT_UP])
def test_nmt_state_other_than_operational(state):
    found = evaluate(context(healthy(), healthy('crank', 2, nmt_state=state)))
    assert [(f.cause, f.drive, f.node_id) for f in found] == [(FaultCause.NMT_STATE, 'crank', 2)]
    assert state.name.lower() in found[0].detail


def test_emcy_reports_code_and_meaning():
    found = evaluate(context(healthy(active_emcy=Emcy(0x2310, 0x03))))
    assert [f.cause for f in found] == [FaultCause.EMCY]
    assert '0x2310' in str(found[0]) and 'over current' in str(found[0])


def test_bus_down_and_error_passive():
    down = BusObservation(down='send failed: Network is down')
    assert causes(context(bus=down)) == [(FaultCause.BUS_DOWN, None)]
    passive = BusObservation(error_passive=True)
    assert causes(context(bus=passive)) == [(FaultCause.BUS_ERROR_PASSIVE, None)]


def test_tpdo_missing_counts_syncs():
    assert causes(context(healthy(syncs_since_tpdo=2))) == []
    assert causes(context(healthy(syncs_since_tpdo=3))) == [(FaultCause.TPDO_MISSING, 'yaw')]


def test_sync_missing_only_when_the_kernel_produces_it():
    assert causes(context(bus=BusObservation(last_sync_seen=None), now=10.2)) == []
    assert causes(context(bus=BusObservation(last_sync_seen=10.0), now=10.04)) == []
    assert causes(context(bus=BusObservation(last_sync_seen=10.0), now=10.06)) == [
        (FaultCause.SYNC_MISSING, None)
    ]


def test_following_error_by_window_and_by_the_drives_bit():
    assert causes(context(healthy(following_error_counts=-1000))) == []
    assert causes(context(healthy(following_error_counts=-1001))) == [
        (FaultCause.FOLLOWING_ERROR, 'yaw')
    ]
    assert causes(context(healthy(statusword=OPERATION_ENABLED | 0x2000))) == [
        (FaultCause.FOLLOWING_ERROR, 'yaw')
    ]
    assert (
        causes(context(healthy(following_error_counts=10**6, following_error_window_counts=0)))
        == []
    )


def test_drive_fault_and_drive_disabled_are_distinct():
    assert causes(context(healthy(statusword=FAULT))) == [(FaultCause.DRIVE_FAULT, 'yaw')]
    assert causes(context(healthy(statusword=QUICK_STOP_ACTIVE))) == [
        (FaultCause.DRIVE_DISABLED, 'yaw')
    ]
    assert causes(context(healthy(statusword=0x004F))) == [(FaultCause.DRIVE_DISABLED, 'yaw')]


def test_position_out_of_range_with_the_window_as_margin():
    assert causes(context(healthy(position_counts=6000))) == []
    assert causes(context(healthy(position_counts=6001))) == [
        (FaultCause.POSITION_OUT_OF_RANGE, 'yaw')
    ]
    assert causes(context(healthy(position_counts=-6001))) == [
        (FaultCause.POSITION_OUT_OF_RANGE, 'yaw')
    ]
    assert causes(context(healthy(position_counts=10**9, position_range_counts=None))) == []


def test_unarmed_rules_stay_quiet():
    sick = healthy(statusword=FAULT, syncs_since_tpdo=9, last_heartbeat=0.0)
    assert causes(context(sick, armed=())) == []
    assert causes(context(sick, armed=COMMUNICATION_RULES)) == [(FaultCause.HEARTBEAT_LOST, 'yaw')]
    assert {c for c, _ in causes(context(sick, armed=CYCLE_RULES))} == {
        FaultCause.HEARTBEAT_LOST,
        FaultCause.TPDO_MISSING,
    }


def test_error_frames_decode():
    assert bus_error_from_frame(CAN_ERR_CRTL, bytes([0, CAN_ERR_CRTL_RX_PASSIVE]) + bytes(6)) == (
        False,
        True,
    )
    assert bus_error_from_frame(CAN_ERR_BUSOFF, bytes(8)) == (True, False)
    assert bus_error_from_frame(CAN_ERR_CRTL, bytes(8)) == (False, False)


def test_report_names_drive_node_cause_and_detail():
    (fault,) = evaluate(context(healthy('crank', 2, syncs_since_tpdo=4)))
    assert str(fault) == 'crank (node 2): TPDO1 missing: no TPDO1 for 4 SYNC cycles (limit 3)'
