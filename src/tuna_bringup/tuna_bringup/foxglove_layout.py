"""The Foxglove layout of the live view (config/foxglove_layout.json), generated here.

The file is the layout JSON the Foxglove app exports and imports (Layouts > Import from file):
``configById`` (panel id 'Type!name' -> panel config), ``layout`` (the split tree of panel ids,
``first``/``second``/``direction``/``splitPercentage``), ``globalVariables``, ``userNodes``,
``playbackConfig``. Each panel config is built with the typed layout model of the Foxglove SDK
(foxglove.layouts: ThreeDeeConfig, PlotConfig, DiagnosticsSummaryConfig), so its keys and values
are the documented ones; a custom panel title is the config's ``foxglovePanelTitle``.

    cd src/tuna_bringup && ../../scripts/with-env python -m tuna_bringup.foxglove_layout \
        > config/foxglove_layout.json
"""

import json
import sys
from typing import Dict, List, Optional

import foxglove.layouts as fl
from tuna_common import names

# A joint's angle and its reference share a colour family: measured solid, reference dashed.
COLOURS = ('#1f77b4', '#d62728', '#2ca02c', '#9467bd', '#ff7f0e')


def _config(model: object, title: str) -> Dict:
    cfg = json.loads(model.to_json())
    cfg['foxglovePanelTitle'] = title
    return cfg


def _series(path: str, label: str, colour: str, dashed: bool = False) -> fl.PlotSeries:
    return fl.PlotSeries(value=path, label=label, color=colour, enabled=True,
                         timestamp_method='receiveTime',
                         line_style='dashed' if dashed else None)


def _plot(series: List[fl.PlotSeries], y_label: str, title: str) -> Dict:
    return _config(fl.PlotConfig(
        paths=series, show_legend=True, legend_display='floating',
        floating_legend_position='top-left', show_x_axis_labels=True, show_y_axis_labels=True,
        is_synced=True, x_axis_val='timestamp', y_axis_label=y_label,
        time_window_mode='sliding', following_view_width=5.0, playback_bar_position='right'),
        title)


def panels(ns: str = names.DEFAULT_NAMESPACE, n_joints: int = names.N_JOINTS_DEFAULT
           ) -> Dict[str, Dict]:
    """Panel id -> config: the 3-D scene, one plot per joint (angle and reference), speed,
    coil voltages, swing estimates, and the diagnostics summary."""
    def t(topic: str) -> str:
        return topic if topic.startswith('/') else f'{ns.rstrip("/")}/{topic}'

    out = {'3D!tuna': _config(fl.ThreeDeeConfig(
        follow_tf=names.FRAME_ODOM, fixed_frame=names.FRAME_ODOM, follow_mode='follow-pose',
        camera_state=fl.ThreeDeeCameraState(
            distance=1.6, perspective=True, phi=50.0, theta_offset=-60.0,
            target_offset=(0.6, 0.0, 0.0), fovy=45.0, near=0.01, far=100.0),
        scene=fl.BaseRendererSceneSettings(
            transforms=fl.BaseRendererTransforms(show_label=False, axis_size=0.04)),
        layers={'grid': fl.BaseRendererGridLayerSettings(
            visible=True, instance_id='grid', frame_id=names.FRAME_ODOM, size=4.0,
            divisions=40, color='#248eff40')},
        topics={
            # The URDF from the latched description; its joints move with /tf.
            t(names.ROBOT_DESCRIPTION): fl.BaseRendererUrdfTopicSettings(
                visible=True, control_mode='transforms', display_mode='auto'),
            # The head's trail and the caption (visualization_msgs/MarkerArray).
            t(names.MARKERS): fl.BaseRendererRosMarkerTopicSettings(visible=True),
            # The body's meshes as frame-locked markers: drawn from TF alone, even where the
            # URDF's package:// meshes cannot be resolved (a recording opened elsewhere).
            t(names.BODY_MARKERS): fl.BaseRendererRosMarkerTopicSettings(visible=True),
        }), 'fish (odom)')}
    for i in range(1, n_joints + 1):
        c = COLOURS[(i - 1) % len(COLOURS)]
        out[f'Plot!joint{i}'] = _plot([
            _series(f'{t(names.JOINT_STATES)}.position[{i - 1}]', f'joint{i} angle', c),
            _series(f'{t(names.joint_reference(i))}.angle', f'joint{i} reference', c,
                    dashed=True)], 'rad', f'joint {i}: angle and reference')
    out['Plot!speed'] = _plot([_series(f'{t(names.ODOM)}.twist.twist.linear.x', 'speed',
                                       COLOURS[0])], 'm/s', 'speed (head, forward)')
    out['Plot!coils'] = _plot([
        _series(f'{t(names.coil_command(i))}.voltage', f'joint{i} coil',
                COLOURS[(i - 1) % len(COLOURS)]) for i in range(1, n_joints + 1)],
        'V', 'coil voltages')
    out['Plot!swing'] = _plot([
        _series(f'{t(names.swing_estimate(i))}.amplitude', f'joint{i} estimate',
                COLOURS[(i - 1) % len(COLOURS)]) for i in range(1, n_joints + 1)],
        'rad', 'swing amplitude estimates')
    out['DiagnosticSummary!graph'] = _config(fl.DiagnosticsSummaryConfig(
        topic_to_render=names.DIAGNOSTICS, min_level=0, pinned_ids=[], hardware_id_filter='',
        sort_by_level=True, seconds_until_stale=5.0), 'diagnostics')
    return out


def _split(items: List, direction: str) -> object:
    """Equal parts of a row or column as the binary split tree."""
    if len(items) == 1:
        return items[0]
    return {'first': items[0], 'second': _split(items[1:], direction),
            'direction': direction, 'splitPercentage': round(100.0 / len(items), 1)}


def layout(ns: str = names.DEFAULT_NAMESPACE,
           n_joints: int = names.N_JOINTS_DEFAULT) -> Dict:
    ids = list(panels(ns, n_joints))
    joints = [p for p in ids if p.startswith('Plot!joint')]
    return {
        'configById': panels(ns, n_joints),
        'globalVariables': {},
        'userNodes': {},
        'playbackConfig': {'speed': 1.0},
        'layout': {
            'first': {'first': '3D!tuna', 'second': 'DiagnosticSummary!graph',
                      'direction': 'column', 'splitPercentage': 70.0},
            'second': {'first': _split(joints, 'column'),
                       'second': _split(['Plot!speed', 'Plot!coils', 'Plot!swing'], 'column'),
                       'direction': 'row', 'splitPercentage': 50.0},
            'direction': 'row', 'splitPercentage': 40.0},
    }


def to_json(data: Dict) -> str:
    return json.dumps(data, indent=2) + '\n'


def main(argv: Optional[List[str]] = None) -> int:
    sys.stdout.write(to_json(layout()))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
