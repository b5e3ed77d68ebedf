"""Short lessons for class: what each overlay shows, and one exercise per scenario.

Written for a student who knows basic mechanics (forces, moments, friction) but not
humanoid control. The 3-D view's "Lessons" tab and the landing page both read them
from here, so there is one text to keep correct. Texts use a small Markdown subset
(paragraphs, ``- `` lists, ``**bold**``, ``*italic*``, `` `code` ``) that
:func:`markdown_to_html` renders for the landing page.

Numbers quoted in the texts are for TALOS (90.3 kg, weight m g ≈ 886 N, soles
0.21 × 0.13 m) and the controller's defaults.
"""

from __future__ import annotations

import html
import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Lesson:
    """One short text: an overlay explained, or a guided exercise."""

    key: str
    """Stable identifier (overlay key or scenario name)."""
    title: str
    text: str
    """Markdown subset (module docstring)."""


CONCEPTS: tuple[Lesson, ...] = (
    Lesson(
        "support_polygon",
        "The support polygon",
        """The **support polygon** (dark outline on the floor) is the convex hull
of the feet on the ground. With no other forces than gravity and the ground, a robot
standing still is balanced exactly when its **centre of mass** (CoM, the sphere, with
its shadow on the floor) lies above this polygon: gravity then passes through the
area where the ground can push back.

- The feet can only push, never pull, so the ground force acts inside the polygon.
- The point where the resulting ground force acts is the **ZMP** (zero-moment point,
  the centre of pressure). It always stays inside the polygon.
- Pushes accelerate the CoM; the ZMP moves to stop it.

The *floor map* beside the robot shows these floor drawings 2.5 times larger, seen
from above (x forward, y to the robot's left).""",
    ),
    Lesson(
        "com_region",
        "Why the CoM leaves the polygon when pushing a table",
        """The blue area is where the CoM can be in **static equilibrium** with
the forces the hands feel right now. Without hand forces it is the support polygon.

Push a table with 80 N with the hands h ≈ 0.74 m above the soles: the table pushes
the hands back with 80 N. That force tips the robot backwards with a moment of
80 N × 0.74 m ≈ 59 N·m about the feet. Gravity can cancel it only if the CoM moves
forward by F h / (m g) = 59 / 886 ≈ 6.7 cm (measured in the lab: 6.5 cm). So the
whole blue area slides forward, and the CoM may leave the support polygon while the
ZMP stays inside. The same reasoning
explains why you lean into a heavy door, and lean back carrying a box.""",
    ),
    Lesson(
        "giwc_slice",
        "What the GIWC slice shows",
        """The **GIWC** (gravito-inertial wrench cone, paper eq. 8) is the set of
all total wrenches (force and moment) the balancing contacts can exert on the robot:
every foot force inside its friction pyramid, above a minimum normal force, with its
centre of pressure inside the sole. It is 6-dimensional; the view shows a 3-D
**slice**: the total forces possible while the contacts also supply the moment about
the CoM that balance needs now.

- The red dot is the force the contacts must supply: the weight minus the hand
  forces (eq. 12). Inside the polytope the robot can stand still.
- Its distances d_i to the faces (eq. 11) measure how much more the robot could
  resist in each direction; the smallest is the **stability margin**, shown as the
  colour of the CoM sphere (green = large, red = none).
- Scale: the polytope is drawn at 1 m = 1500 N, clipped at 1350 N upwards.""",
    ),
    Lesson(
        "potential",
        "What H and its gradient do",
        """The controller of the paper does not follow a fixed CoM target. It
moves the CoM down the potential **H = Σ 1/d_i** (eq. 13): H is small when the
required wrench is far from every face of the GIWC and grows to infinity at a face.

- The coloured curves on the floor are level sets of H (green near its minimum, red
  far from it); they are centred on the best CoM position for the current forces.
- The teal arrow at the CoM shadow is **−k_b ∇H** (eq. 14–15), the horizontal
  force the controller applies to the CoM. It vanishes at the minimum.
- Switch the mode to ``com_compliance`` to compare with a plain spring to a fixed CoM
  (ref. [5]): it does not move the CoM when the hands are loaded.""",
    ),
    Lesson(
        "contact_forces",
        "Contact forces, friction pyramids and the ZMP",
        """Blue arrows are the foot forces the controller **commands** (the
wrench-distribution QP, eq. 4–6); orange arrows are those MuJoCo **measures** in the
ankle force sensors. They agree when the robot is quasi-static. Purple arrows at the
hands are the forces the controller expects from the environment there.

- The thin pyramids are the linearised friction cones |f_x|, |f_y| ≤ μ f_z (μ = 0.7):
  a contact force outside its pyramid would slip.
- The blue and orange discs on the floor are the commanded and measured ZMP:
  ZMP = (h f_x − τ_y, h f_y + τ_x) / f_z for the total ground wrench at the origin.
- Red arrows are external pushes; the magenta one is your shift-drag.""",
    ),
    Lesson(
        "contact_switch",
        "What a contact switch does",
        """A robot may balance on other contacts than its two feet, for example
the left foot and the right hand on a table, to free the right foot for a task.
Each **contact configuration** has its own GIWC and its own best CoM position (the
minimum of its H, eq. 16).

A **contact switch** (Algorithm 1) moves the balancing wrench smoothly from the old
GIWC to the new one while both sets of contacts touch: the load shifts gradually,
the foot to be lifted is unloaded before it leaves the ground, and the robot never
relies on a contact it is about to lose. The H plot shows one line per candidate
configuration: a switch is safe when the new configuration's H is finite.""",
    ),
    Lesson(
        "feasible_region",
        "Why the arms cannot hold more: the feasible region",
        """The CoM region assumes that every contact pushes as hard as friction
and its sole allow. A hand is at the end of an arm, and TALOS's arms are weak: the
elbow gives at most 17.9 N·m and the first wrist joint 3 N·m. A force w at the hand
costs each joint of the arm τ = g − Jᵀw (J the arm's Jacobian, g what the arm's own
weight takes), so the hand can push only as hard as its weakest joint allows — and
how hard depends on the posture.

- Turn on **Controller ▸ Actuation-aware sets**: each balancing contact's set then
  holds its limb's joint limits too (85 % of each, the rest is kept for the posture
  task). The QP never asks an arm for more, and a supporting hand's load cap comes
  from its arm instead of the fixed 60 N (status: ``normal_force_caps``).
- The orange outline, **Feasible region (joints)**, is where the CoM could stand
  still with those sets: an LP per edge at the current posture.
- Try it in *Contact switching*, once the robot stands on its left foot and right
  hand: with the fixed 60 N the arm's joints sit at their limits (the status'
  ``limb_torque_ratios`` reads 1); with the arm's own set the hand carries about
  a quarter of that and the arm keeps a margin. A box that needs more than the arms
  have is too heavy, whatever the feet could do.""",
    ),
)
"""One lesson per overlay idea, in the order a class would meet them."""

EXERCISES: tuple[Lesson, ...] = (
    Lesson(
        "standing",
        "Exercise — standing",
        """1. Switch on *Support polygon*, *CoM region* and *Level sets of H*.
2. In *External forces*, pick ``right_hand`` and move **Fx** to −80 N (the hand
   is pulled backwards): the blue CoM region and the level sets slide forward, and
   the CoM follows them (about 5 cm). Already here the right wrist sits at its
   torque limit: the arm cannot hold the pull, so it gives way and swings back,
   and the balance counts the force the hand's F/T sensor feels instead; TALOS
   holds it for minutes. The status block says so (*About to give way*: the right
   arm at its limits, the hand giving way; the margin bar red with the newtons
   still to spare). At −100 N the
   right elbow and wrist sit at their torque limits, the pull turns TALOS on its
   heels (10–25°), and then it stands for minutes. A little more at once
   (−105 N) and it falls within 2 s. Grown slowly instead — 10 N more every 3 s —
   TALOS leans into it and holds −170 N, its arm stretched out behind.
3. Shift-drag the torso gently sideways (30–50 N). The controller does not know
   this push (it only knows the forces its hand compliances feel), so the CoM
   region stays put while the CoM is pushed towards its edge: the margin shrinks and
   the CoM sphere turns yellow. Release: it turns green again. A steady 50 N
   sideways at the torso is held; near 100 N the robot falls within 2 s.
4. Press **Push from behind** (300 N for 0.1 s) in both controller modes.""",
    ),
    Lesson(
        "box_carry",
        "Exercise — carrying a box",
        """At 6.5 s a person hands the robot a 10 kg box (the brown box between
the hands); at 19.5 s they take it back. The controller is not told.

1. Watch the hands sag as they take the box: their compliances now feel its weight,
   and the CoM region moves **backwards**, because the load in front of the feet
   must be balanced by the body behind them.
2. Predict the shift: a load F at a distance d ≈ 0.14 m in front of the feet moves
   the CoM back by about F d / (m g) ≈ 98 × 0.14 / 886 ≈ 1.5 cm. Compare with the
   CoM plot.
3. Watch the red dot in the GIWC slice rise: the feet now carry the box too.
4. Press **Reset** and try a load by hand: *External forces*, −60 N in z at each
   hand.""",
    ),
    Lesson(
        "box_carry_25kg",
        "Exercise — the paper's 25 kg box",
        """The paper's robot carried 25 kg (245 N). Stock TALOS's arms are much
weaker: their torque limits, not balance, bound the load. On the stock robot the
torso pitch joint (``torso_2_joint``, 78 N·m) is the first to saturate above about
10 kg.

1. This scenario runs on ``talos_strong_arms``, a variant with raised arm and
   torso limits — *not the real robot*. At 6.5 s the 25 kg box is handed over: the
   CoM moves back by about 4 cm and the margin stays large.
2. Load ``box_carry`` (stock TALOS) and press **25 kg box in the hands**: the
   torso pitch sits at its 78 N·m limit and the torso folds forward about 45°,
   while the feet still balance — the status names the saturated joint: balance is
   not the limit, the actuators are.""",
    ),
    Lesson(
        "table_push",
        "Exercise — pushing a table",
        """The script pushes the table (4–12 s), then the hands let go of it and
go back to where they started (13–16 s). Do the exercise after that, from 16 s on.

1. Press **80 N table push**: the hands now feel 80 N backwards, as if they pushed a
   table, at h ≈ 0.92 m above the soles in this arm posture.
2. Watch the CoM region and the CoM move forward: statics says F h / (m g) =
   80 × 0.92 / 886 ≈ 8.3 cm; the lab moves it about 8 cm (± 1 cm), while the
   measured ZMP stays inside the feet.
3. Press *Clear all*, switch the controller mode to ``com_compliance`` and press the
   preset again: the CoM stays put (within 1 cm) and the ZMP moves about 8 cm
   (± 2 cm) towards the heels instead — less margin for the same push.""",
    ),
    Lesson(
        "foot_push",
        "Exercise — pushing with a foot",
        """The robot balances on its left foot and right hand; the right foot is
free to push an object.

1. Look at the support polygon: one foot only. The hand contact is not on the floor,
   so the classical polygon misses it, but the GIWC slice includes it.
2. After the script (40 s), apply +100 N in x at ``right_foot``, the free foot
   3 cm above the floor: its compliance gives way — the foot moves about 13 cm
   (± 3 cm) forward — and the push reaches the robot through it. The left foot's
   friction takes it: the measured ground force on the left foot turns about
   75 N (± 15 N) backwards, while the hand, already at its 60 N normal cap,
   changes by under 5 N. The support polygon cannot show any of this; the GIWC
   slice shows how close the hand sits to its limits.""",
    ),
    Lesson(
        "contact_switching",
        "Exercise — switching contacts",
        """The script does the paper's two switches by itself: the right hand onto
the wall (0.5–2.5 s), two feet → two feet + right hand (from 4 s), then → left
foot + right hand (from 17 s). While a switch runs the switch buttons in *Scenario
& contacts* are disabled ("a switch is in progress"); they become available when the
second switch is done, at about 26 s.

1. Watch the H plot: one line per candidate contact configuration. Follow the red
   dot as it moves from one GIWC slice to the other, and the blue foot arrow of the
   right foot shrinking to zero before the foot is freed.
2. From 26 s on, press *Switch to left foot*: the load leaves the hand and the robot
   stands on one foot. The list now offers the way back first.
3. Press *Put right foot down: left foot + right foot* (*Switch to left foot +
   right foot* if the foot still touches the floor): the right foot goes back to
   where it left the floor (within 2 cm), the load shifts back onto both feet, and
   the robot stands.
4. Why is each switch smooth? Both GIWCs are convex and both contact sets touch
   during the switch, so every blend of the two wrenches is feasible.""",
    ),
)
"""One guided exercise per scenario name."""


def exercise_for(scenario: str) -> Lesson | None:
    """The exercise of ``scenario``, or None when there is none."""
    for lesson in EXERCISES:
        if lesson.key == scenario:
            return lesson
    return None


def all_lessons() -> tuple[Lesson, ...]:
    """Concepts first, then exercises."""
    return CONCEPTS + EXERCISES


_INLINE = (
    (re.compile(r"\*\*(.+?)\*\*"), r"<strong>\1</strong>"),
    (re.compile(r"\*(.+?)\*"), r"<em>\1</em>"),
    (re.compile(r"``(.+?)``"), r"<code>\1</code>"),
    (re.compile(r"`(.+?)`"), r"<code>\1</code>"),
)


def _inline(text: str) -> str:
    out = html.escape(text, quote=False)
    for pattern, replacement in _INLINE:
        out = pattern.sub(replacement, out)
    return out


def markdown_to_html(text: str) -> str:
    """HTML of the lesson Markdown subset: paragraphs, ``- `` and ``1. `` lists."""
    blocks: list[str] = []
    items: list[str] = []
    list_tag = ""
    paragraph: list[str] = []

    def flush_paragraph() -> None:
        if paragraph:
            blocks.append(f"<p>{_inline(' '.join(paragraph))}</p>")
            paragraph.clear()

    def flush_list() -> None:
        nonlocal list_tag
        if items:
            body = "".join(f"<li>{_inline(i)}</li>" for i in items)
            blocks.append(f"<{list_tag}>{body}</{list_tag}>")
            items.clear()
        list_tag = ""

    for raw in text.splitlines():
        line = raw.strip()
        bullet = re.match(r"^(- |\d+\. )(.*)$", line)
        if not line:
            flush_paragraph()
            flush_list()
        elif bullet:
            flush_paragraph()
            tag = "ul" if bullet.group(1) == "- " else "ol"
            if list_tag and tag != list_tag:
                flush_list()
            list_tag = tag
            items.append(bullet.group(2))
        elif items and raw.startswith("  "):
            items[-1] += " " + line  # continuation of a list item
        else:
            flush_list()
            paragraph.append(line)
    flush_paragraph()
    flush_list()
    return "".join(blocks)


def lessons_html() -> str:
    """The lesson list for the landing page: one collapsible section per lesson."""
    parts = []
    for group, lessons in (("Concepts", CONCEPTS), ("Exercises", EXERCISES)):
        parts.append(f"<h3>{group}</h3>")
        for lesson in lessons:
            parts.append(
                f'<details id="lesson-{lesson.key}"><summary>'
                f"{html.escape(lesson.title)}</summary>"
                f"{markdown_to_html(lesson.text)}</details>"
            )
    return "\n".join(parts)
