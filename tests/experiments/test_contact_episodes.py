"""experiments.contact_episodes: the contact jump's MuJoCo scenes."""

import numpy as np
import pytest

from vlwip_jax import default_params
from vlwip_jax.experiments import contact_episodes

P = default_params()


def test_a_step_task_gets_a_heightfield_of_its_profile_and_the_pit_its_box_floors():
    """The contact jump's MuJoCo scene: the step up as a heightfield holding
    the task's own profile (0 before the face, the rise on the top), the pit
    as T3's box floors; a wheel set down on the step's top settles at
    ``R_w + rise`` above z = 0."""
    import mujoco

    from vlwip_jax.sim import mujoco_model
    from vlwip_jax.tasks.contact_jump import ContactJumpTask

    step = ContactJumpTask(step_height=0.2).validate()
    model, ground = contact_episodes.contact_jump_scene(P, step)
    assert model.nhfield == 1 and float(model.hfield_size[0, 2]) == pytest.approx(0.2)
    spec = mujoco_model.HFieldSpec(spacing=contact_episodes.STEP_HFIELD_SPACING)
    heights = np.asarray(model.hfield_data[:spec.ncol], float) * 0.2
    np.testing.assert_allclose(heights, np.asarray(ground.height(spec.xs)), atol=1e-6)
    assert heights[spec.xs < 0.98].max() < 1e-6 and heights[spec.xs > 1.02].min() > 0.2 - 1e-6
    pit_model, _ = contact_episodes.contact_jump_scene(P, ContactJumpTask().validate())
    assert pit_model.nhfield == 0
    # physics: dropped onto the top at x = 1.5 m, the wheel comes to rest on it
    from vlwip_jax.model.state import S, upright_at_rest
    from vlwip_jax.sim.mujoco_state import apply_control, qpos_to_state, state_from_template

    data = mujoco.MjData(model)
    start = upright_at_rest(P)
    start[S.x], start[S.z] = 1.5, 0.2 + float(P.R_w) + 0.02
    state_from_template(model, data, start)
    for _ in range(300):  # 0.3 s: the 2 cm drop takes 64 ms
        apply_control(data, [0.0, float(P.m_b * P.g)])
        mujoco.mj_step(model, data)
    assert qpos_to_state(model, data)[S.z] == pytest.approx(0.2 + float(P.R_w), abs=3e-3)


def test_progress_lines_name_the_plans_own_terrain():
    from vlwip_jax.tasks.contact_jump import ContactJumpTask
    assert contact_episodes.terrain_text(ContactJumpTask(gap_end=1.7)) == (
        "pit [1, 1.7] m, 1 m deep")
    step = ContactJumpTask(step_height=0.2, step_position=1.2)
    assert contact_episodes.terrain_text(step) == "a 0.2 m step up at x = 1.2 m"
