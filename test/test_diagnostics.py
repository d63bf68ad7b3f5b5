"""Specification of `zupt_ros.ros.diagnostics.ratio_check`: the node's filter / analytic ratio
WARN, suppressed (and said so) while the bound's validity flags are raised;
`validity_report`, what ~/analytic_validity carries (level OK / WARN, the reasons, the
ratios); and `assess`'s WARN on bunched stamps (`InputGate.short_step_fraction` above
`input_gate.STAMP_BUNCHING_WARN`: stamps taken on delivery, in packets)."""

import math

from zupt_ros.ros.diagnostics import OK, RATIO_WARN, WARN, ratio_check, validity_report

VALID = {'vrw_ratio': 0.01, 'vrw_flag': False, 'high_arw_ratio': 0.02, 'high_arw_flag': False}


def test_warns_above_the_threshold_while_the_model_applies():
    warning, note = ratio_check(RATIO_WARN * 1.5, VALID)
    assert warning == 'filter sigma exceeds analytic bound by 4.5x' and note is None
    assert ratio_check(RATIO_WARN * 0.9, VALID) == (None, None)
    assert ratio_check(math.nan, VALID) == (None, None)


def test_suppressed_with_the_reason_while_a_flag_is_raised():
    vrw = {**VALID, 'vrw_ratio': 1.16, 'vrw_flag': True}
    warning, note = ratio_check(20.0, vrw)
    assert warning is None
    assert note == ('filter/analytic ratio check suppressed: the analytic model does not apply '
                    '(VRW not negligible (ratio 1.2 > 0.1)); ratio 20.0')
    both = {**vrw, 'high_arw_ratio': 0.85, 'high_arw_flag': True}
    _, note = ratio_check(1.0, both)
    assert 'VRW not negligible' in note and 'high ARW (ratio 0.85 > 0.1)' in note


def test_unknown_validity_keeps_the_check():
    assert ratio_check(5.0, None)[0] == 'filter sigma exceeds analytic bound by 5.0x'


def test_validity_report_is_ok_while_the_model_applies_and_warn_with_the_reasons():
    level, message, values = validity_report(VALID)
    assert (level, message) == (OK, 'the analytic model applies')
    assert values == {'analytic_valid': True, 'analytic_vrw_ratio': 0.01,
                      'analytic_high_arw_ratio': 0.02}
    level, message, values = validity_report({**VALID, 'vrw_ratio': 0.46, 'vrw_flag': True})
    assert (level, message) == (WARN, 'VRW not negligible (ratio 0.46 > 0.1)')
    assert values['analytic_valid'] is False
    assert validity_report(None) is None  # gait unknown: no bound, nothing to say


def _snapshot(short_step_fraction):
    from zupt_ros.ros.diagnostics import DiagnosticSnapshot

    return DiagnosticSnapshot(
        state=None, gait={}, input_rate_hz=400.0, nominal_rate_hz=0.0, navigator_rate_hz=400.0,
        imu_publishers=1, messages_received=4000, samples_accepted=4000, poses_published=0,
        rejections={}, clipped={}, gaps=0, realignments=0, internal_errors=0, latency={},
        wall_s=10.0, last_arrival_s=10.0, rate_known=True, last_stance_t_s=None,
        short_step_fraction=short_step_fraction)


def test_bunched_stamps_warn_and_a_sensor_s_own_jittered_ones_do_not():
    from zupt_ros.core.input_gate import STAMP_BUNCHING_WARN
    from zupt_ros.ros.diagnostics import DiagnosticMark, assess, diagnostic_values

    mark = DiagnosticMark(wall_s=9.0, messages_received=3600, samples_accepted=3600)
    for fraction, warned in ((0.75, True), (STAMP_BUNCHING_WARN + 0.01, True),
                             (0.125, False), (0.0, False), (math.nan, False)):
        snap = _snapshot(fraction)
        values = diagnostic_values(snap)
        assert values['short_step_fraction'] == fraction or math.isnan(fraction)
        verdict = assess(snap, values, mark)
        assert any('stamps bunched' in w for w in verdict.warnings) is warned
