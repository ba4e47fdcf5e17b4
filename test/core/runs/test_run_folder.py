"""Run folder: tables, parameters and manifest survive a write and a read."""

import math

import numpy as np
import pytest

from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.runs.run_folder import (
    FORMAT,
    TABLE_COLUMNS,
    BusInfo,
    RunFolder,
    RunFolderError,
    RunManifest,
)


def test_every_table_round_trips_with_nan_and_full_precision(tmp_path):
    folder = RunFolder(tmp_path / 'run')
    rng = np.random.default_rng(1)
    for table, columns in TABLE_COLUMNS.items():
        rows = rng.normal(size=(17, len(columns)))
        rows[:, 0] = np.arange(17) * 0.004 + 1234.5
        rows[3, -1] = math.nan
        assert folder.write_table(table, rows.tolist()) == 17
        back = folder.read_table(table)
        assert back.columns == columns
        np.testing.assert_allclose(back.data, rows, rtol=1e-11, equal_nan=True)
        np.testing.assert_array_equal(back.time_s, back[columns[0]])


def test_empty_table_reads_as_zero_rows(tmp_path):
    folder = RunFolder(tmp_path)
    folder.write_table('setpoint', [])
    table = folder.read_table('setpoint')
    assert len(table) == 0
    assert table.data.shape == (0, len(TABLE_COLUMNS['setpoint']))


def test_wrong_row_length_and_unknown_table_are_refused(tmp_path):
    folder = RunFolder(tmp_path)
    with folder.table_writer('setpoint') as writer, pytest.raises(RunFolderError):
        writer.write_row([1.0, 2.0])
    with pytest.raises(RunFolderError):
        folder.table_path('nonsense')


def test_a_table_with_other_columns_is_refused(tmp_path):
    folder = RunFolder(tmp_path)
    folder.table_path('setpoint').write_text('time_s,yaw_deg\n0,1\n')
    with pytest.raises(RunFolderError, match='columns'):
        folder.read_table('setpoint')


def test_parameters_round_trip_through_a_ros_parameters_file(tmp_path, platform_yaml):
    params = load_parameters(platform_yaml)
    params['demo.extra_flag'] = True
    folder = RunFolder(tmp_path)
    folder.write_parameters(params)
    assert folder.read_parameters() == params
    # The same file is what a node's --params-file would load.
    assert load_parameters(folder.file('params.yaml')) == params


def test_manifest_round_trip_keeps_every_field(tmp_path):
    manifest = RunManifest(
        name='demo',
        command='spheroplat demo',
        start_time_unix_s=1.7e9 + 0.25,
        bus=BusInfo('virtual', 'virtual', 'spheroplat-demo'),
        input={'kind': 'built-in', 'source': 'demo_drive()'},
        durations_s={'drive': 60.0, 'wall': 61.5},
        counts={'can_frames': 12},
        extra={'fps': 12},
    )
    folder = RunFolder(tmp_path)
    folder.write_manifest(manifest)
    back = folder.read_manifest()
    assert back == manifest
    assert back.format == FORMAT
    assert 'numpy' in back.versions and 'python' in back.versions


def test_a_missing_folder_or_foreign_manifest_is_refused(tmp_path):
    with pytest.raises(RunFolderError):
        RunFolder(tmp_path / 'absent', create=False)
    folder = RunFolder(tmp_path)
    folder.file('run.json').write_text('{"format": "something-else"}')
    with pytest.raises(RunFolderError):
        folder.read_manifest()


def test_counts_rows_and_can_frames(tmp_path):
    folder = RunFolder(tmp_path)
    folder.write_table('vehicle', [[0.0] * 7, [0.01] * 7])
    folder.can_log.write_text('(1.000000) vcan0 181#00 R\n(1.010000) vcan0 182#01 R\n')
    assert folder.count_rows() == {'vehicle': 2, 'can_frames': 2}


def test_evaluation_round_trip(tmp_path):
    folder = RunFolder(tmp_path)
    folder.write_evaluation({'score': np.float64(0.5), 'axes': {'x': 1.0}})
    assert folder.read_evaluation() == {'score': 0.5, 'axes': {'x': 1.0}}
