"""What perception needs from an active goal: the prompt list and the similarity caption."""

from __future__ import annotations

from dataclasses import dataclass

from services.common.messages import ActiveGoal


@dataclass(frozen=True)
class GoalSpec:
    """Per-goal perception inputs.

    ``prompts``: detector prompts, target first then canonical context labels (ParsedGoal.prompts).
    ``caption``: the text whose dense per-pixel similarity feeds the value map; the full caption in
    ``contextnav`` mode, the bare target category in ``vlfm`` mode (the baseline's prompt).
    """

    goal_id: str
    episode_id: str
    target: str
    prompts: tuple[str, ...]
    caption: str

    @classmethod
    def from_active(cls, goal: ActiveGoal) -> GoalSpec:
        parsed = goal.parsed
        caption = parsed.target if goal.options.mode == "vlfm" else parsed.caption
        prompts = tuple(dict.fromkeys(p.strip() for p in parsed.prompts if p.strip()))
        if not prompts:
            raise ValueError("goal has an empty prompt list")
        return cls(goal_id=goal.goal_id, episode_id=goal.episode_id, target=parsed.target,
                   prompts=prompts, caption=caption)
