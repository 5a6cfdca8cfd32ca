"""SBL (Sánchez & Latombe's single-query bi-directional lazy planner) as a Python ``ompl.base.Planner``.

The ompl 2.0.1 Python bindings do not expose ``ompl::geometric::SBL``; this is a line-by-line port of OMPL's
``src/ompl/geometric/planners/sbl/src/SBL.cpp`` (and of the ``ompl::PDF`` it uses), running on OMPL's own
objects through the bindings: the start/goal states come from the planner's ``PlannerInputStates`` (goal
states are sampled from the ``GoalSampleableRegion``, e.g. every IK branch of a ``GoalStates``, and become
goal-tree roots), new states come from ``si.allocValidStateSampler().sampleNear`` (OMPL's
UniformValidStateSampler: uniform in the box of half-width ``range`` around the selected state, up to 100
tries, each state-validity checked), edges are checked lazily with ``si.checkMotion`` (the discrete motion
validator at the space's resolution) and the random choices use an ``ompl.util.RNG`` created with the
planner, so ``RNG.setSeed`` before creating the planner replays a run exactly.

The algorithm (as OMPL's):

* two trees, one rooted at the start state(s), one at the goal states; each keeps a grid over a projection
  of the state space and a PDF over the occupied cells with weight 1/(motions in the cell), so sparse
  cells are expanded first;
* per iteration the trees alternate; a goal state is added as a new goal root while fewer goals were
  sampled than half the goal tree's size; a cell is drawn from the PDF, a motion uniformly from the cell,
  and a valid state sampled within ``range`` of it is added as its child *without checking the edge*;
* if the new state's cell is occupied in the other tree, a random motion of that cell is the connection
  candidate: a copy of it is added as a child of the new motion and both branches are validated from
  their roots (``isPathValid``); the first invalid edge removes that motion with its subtree from the tree,
  grid and PDF; when both branches are valid the path start root → … → goal root is the solution.

Deviations from OMPL's C++:

* default projection: OMPL uses the state space's default projection (a random linear one for
  RealVectorStateSpace(n > 2)); here, with none set, a RealVectorStateSpace gets the orthogonal projection
  on joints (0, 1) (shoulder_pan, shoulder_lift: what the thesis's MoveIt configuration uses for the
  KPIECE family). Cell sizes are OMPL's defaults ((high − low)/20 per projected dimension), set as
  ``ProjectionEvaluator::setup`` does (``setup`` itself is not bound);
* ``removeMotion`` is iterative (same pre-order as OMPL's recursion, so the PDF changes identically)
  instead of recursive, to be safe from Python's recursion limit on deep trees;
* a motion's grid coordinates are computed once and stored instead of being recomputed (same values);
* the sampled state is kept as the motion's state instead of being copied from a scratch state;
* ``PDF.sample`` never steps right past the last node of a row: with r = 1 or with the sums' rounding
  drift OMPL's C++ would read past the end of the row there (undefined behaviour);
* ``getPlannerData`` is not overridden (the trampoline cannot hand the non-copyable PlannerData to
  Python and aborts); ``fillPlannerData(data)`` does OMPL's getPlannerData from Python instead.

States are allocated with ``si.allocState()`` (the bindings free them when the Python object dies, and keep
``si`` alive meanwhile) and are owned by the motions, which this object owns; states handed to C++
(``PathGeometric.append`` clones them, ``addSolutionPath`` shares the path) stay referenced from here.
"""

from __future__ import annotations

import logging

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from .sbl_pdf import PDF

log = logging.getLogger(__name__)

# ompl::magic::MAX_MOTION_LENGTH_AS_SPACE_EXTENT_FRACTION (ompl/tools/config/MagicConstants.h): default range
MAX_MOTION_LENGTH_AS_SPACE_EXTENT_FRACTION = 0.2


class Motion:
    """A tree vertex: the state it leads to, its parent (the state it starts at), its tree's root, whether the
    edge parent → state was checked, its children, and its grid cell coordinates."""

    __slots__ = ("state", "parent", "root", "valid", "children", "coord")

    def __init__(self, state, parent=None, root=None, valid=False, coord=None):
        self.state = state
        self.parent = parent
        self.root = root if root is not None else self
        self.valid = valid
        self.children: list[Motion] = []
        self.coord = coord


class GridCell:
    """A grid cell: the motions whose state projects into it, and its place in the tree's PDF."""

    __slots__ = ("coord", "motions", "pdf_index")

    def __init__(self, coord):
        self.coord = coord
        self.motions: list[Motion] = []
        self.pdf_index = -1


class TreeData:
    """One search tree: its grid (coordinates → cell), its number of motions, the PDF over its cells."""

    __slots__ = ("grid", "size", "pdf")

    def __init__(self):
        self.grid: dict[tuple, GridCell] = {}
        self.size = 0
        self.pdf = PDF()

    def motions(self):
        for cell in self.grid.values():
            yield from cell.motions


class SBL(ob.Planner):
    """Single-query Bi-directional probabilistic roadmap planner with Lazy collision checking (OMPL's
    ``ompl::geometric::SBL``), usable everywhere an OMPL planner is (``SimpleSetup.setPlanner``)."""

    def __init__(self, si, name: str = "SBL"):
        super().__init__(si, name)
        self._si = si  # the Python object: states from si.allocState() keep it alive, and so do we
        self._max_distance = 0.0
        self._proj = None
        self._sampler = None
        self._rng = ou.RNG()  # as the C++ member rng_: seeded at construction from RNG.setSeed's sequence
        self._t_start = TreeData()
        self._t_goal = TreeData()
        self._connection_point = None
        self._coord = None
        self._solutions: list = []  # every path handed to a ProblemDefinition
        self.stats: dict = {}  # of the last solve: iterations, tree sizes, cells, lazily checked/removed
        self._checked = self._removed = 0

    # --- parameters, as OMPL's ---------------------------------------------------------------------
    def setRange(self, distance: float) -> None:
        self._max_distance = float(distance)

    def getRange(self) -> float:
        return self._max_distance

    def setProjectionEvaluator(self, proj) -> None:
        if isinstance(proj, str):
            proj = self._si.getStateSpace().getProjection(proj)
        self._proj = proj

    def getProjectionEvaluator(self):
        return self._proj

    # --- Planner interface ---------------------------------------------------------------------------
    def setup(self):
        super().setup()
        self._configure_projection()
        if self._max_distance < np.finfo(float).eps:  # SelfConfig::configurePlannerRange
            self._max_distance = self._si.getMaximumExtent() * MAX_MOTION_LENGTH_AS_SPACE_EXTENT_FRACTION
        self._coord = np.zeros(self._proj.getDimension(), dtype=np.int32)

    def _configure_projection(self):
        """SelfConfig::configureProjectionEvaluator + ProjectionEvaluator::setup (not bound)."""
        if self._proj is None:
            space = self._si.getStateSpace()
            if isinstance(space, ob.RealVectorStateSpace):
                comps = [0, 1] if space.getDimension() >= 2 else [0]
                self._proj = ob.RealVectorOrthogonalProjectionEvaluator(space, comps)
                self._proj_space = space  # the evaluator keeps a raw pointer to the space
            elif space.hasDefaultProjection():
                self._proj = space.getDefaultProjection()
            else:
                raise RuntimeError("SBL: no projection evaluator specified")
        proj = self._proj
        if not proj.userConfigured():  # default cell sizes (re-derived, as setup does), else inferred
            proj.defaultCellSizes()
            if len(proj.getCellSizes()) == 0 and proj.getDimension() > 0:
                proj.inferCellSizes()
        proj.checkCellSizes()
        proj.checkBounds()

    def clear(self):
        super().clear()
        self._sampler = None
        self._free_memory()
        self._connection_point = None

    def _free_memory(self):
        for tree in (self._t_start, self._t_goal):
            for m in tree.motions():  # break the parent/child cycles so the states are freed now
                m.parent = m.root = None
                m.children = []
            tree.grid.clear()
            tree.pdf.clear()
            tree.size = 0

    def solve(self, ptc):
        self.checkValidity()
        si = self._si
        pdef = self.getProblemDefinition()
        goal = pdef.getGoal()
        if not isinstance(goal, ob.GoalSampleableRegion):
            log.error("%s: Unknown type of goal", self.getName())
            return ob.PlannerStatus(ob.PlannerStatus.UNRECOGNIZED_GOAL_TYPE)
        pis = self.getPlannerInputStates()
        t_start, t_goal = self._t_start, self._t_goal

        st = pis.nextStart()
        while st is not None:
            self._add_motion(t_start, self._root_motion(st))
            st = pis.nextStart()
        if t_start.size == 0:
            log.error("%s: Motion planning start tree could not be initialized!", self.getName())
            return ob.PlannerStatus(ob.PlannerStatus.INVALID_START)
        if not goal.couldSample():
            log.error("%s: Insufficient states in sampleable goal region", self.getName())
            return ob.PlannerStatus(ob.PlannerStatus.INVALID_GOAL)
        if self._sampler is None:
            self._sampler = si.allocValidStateSampler()
        sampler, max_distance = self._sampler, self._max_distance
        log.debug("%s: Starting planning with %d states already in datastructure", self.getName(),
                  t_start.size + t_goal.size)

        solution = None
        self._checked = self._removed = 0
        xstate = si.allocState()
        start_tree = True
        iterations = 0
        while not ptc.eval():
            iterations += 1
            tree = t_start if start_tree else t_goal
            start_tree = not start_tree
            other = t_start if start_tree else t_goal

            # if we have not sampled too many goals already
            if t_goal.size == 0 or pis.getSampledGoalsCount() < t_goal.size // 2:
                st = pis.nextGoal(ptc) if t_goal.size == 0 else pis.nextGoal()
                if st is not None:
                    self._add_motion(t_goal, self._root_motion(st))
                if t_goal.size == 0:
                    log.error("%s: Unable to sample any valid states for goal tree", self.getName())
                    break

            existing = self._select_motion(tree)
            if not sampler.sampleNear(xstate, existing.state, max_distance):
                continue
            motion = Motion(xstate, existing, existing.root)  # the sampled state is the motion's
            xstate = si.allocState()
            existing.children.append(motion)
            self._add_motion(tree, motion)

            solution = self._check_solution(not start_tree, tree, other, motion, goal)
            if solution is not None:
                break
        del xstate

        self.stats = dict(iterations=iterations, start_states=t_start.size, goal_states=t_goal.size,
                          start_cells=len(t_start.grid), goal_cells=len(t_goal.grid),
                          edges_checked=self._checked, motions_removed=self._removed)
        log.debug("%s: Created %u (%u start + %u goal) states in %u cells (%u start + %u goal)",
                  self.getName(), t_start.size + t_goal.size, t_start.size, t_goal.size,
                  len(t_start.grid) + len(t_goal.grid), len(t_start.grid), len(t_goal.grid))
        if solution is None:
            return ob.PlannerStatus(ob.PlannerStatus.TIMEOUT)
        path = og.PathGeometric(si)
        for m in solution:
            path.append(m.state)  # PathGeometric clones the state
        self._solutions.append(path)  # keep the Python object alive next to the C++ shared_ptr
        pdef.addSolutionPath(path, False, 0.0, self.getName())
        return ob.PlannerStatus(ob.PlannerStatus.EXACT_SOLUTION)

    def fillPlannerData(self, data):
        """OMPL's ``getPlannerData`` under another name: start-tree edges parent → child (tag 1), goal-tree
        edges child → parent (tag 2), and the connection. Not an override of ``getPlannerData``: the trampoline
        would have to copy the (non-copyable) PlannerData into Python, which aborts the interpreter ("Critical
        nanobind error"); so C++ callers (SimpleSetup.getPlannerData, Benchmark) get Planner's base version.
        The bindings only expose ``addEdge`` by vertex index (with explicit edge and weight)."""
        try:
            ob.Planner.getPlannerData(self, data)
            PV, edge = ob.PlannerDataVertex, ob.PlannerDataEdge()
            index = {}

            def vertex(state, tag, kind=None):
                k = id(state)
                if k not in index:
                    v = PV(state, tag)
                    index[k] = (data.addStartVertex(v) if kind == "start" else data.addGoalVertex(v)
                                if kind == "goal" else data.addVertex(v))
                return index[k]

            for tree, tag, kind in ((self._t_start, 1, "start"), (self._t_goal, 2, "goal")):
                for m in tree.motions():
                    if m.parent is None:
                        vertex(m.state, tag, kind)
            for tree, tag in ((self._t_start, 1), (self._t_goal, 2)):
                for m in tree.motions():
                    if m.parent is not None:
                        a, b = vertex(m.parent.state, tag), vertex(m.state, tag)
                        if tag == 2:  # goal-tree edges reversed, in the direction of the start tree's
                            a, b = b, a
                        data.addEdge(a, b, edge, ob.Cost(1.0))
            if self._connection_point is not None:
                a, b = self._connection_point
                if id(a) in index and id(b) in index:
                    data.addEdge(index[id(a)], index[id(b)], edge, ob.Cost(1.0))
        except Exception:  # an exception must not cross back into C++ here
            log.exception("%s: getPlannerData failed", self.getName())

    # --- the algorithm ---------------------------------------------------------------------------------
    def _root_motion(self, st) -> Motion:
        s = self._si.allocState()
        self._si.copyState(s, st)  # st belongs to the ProblemDefinition / PlannerInputStates
        return Motion(s, None, None, True)

    def _coords(self, state) -> tuple:
        c = self._coord
        self._proj.computeCoordinates(state, c)
        return tuple(c.tolist())

    def _add_motion(self, tree: TreeData, motion: Motion) -> None:
        if motion.coord is None:
            motion.coord = self._coords(motion.state)
        cell = tree.grid.get(motion.coord)
        if cell is not None:
            cell.motions.append(motion)
            tree.pdf.update(cell, 1.0 / len(cell.motions))
        else:
            cell = GridCell(motion.coord)
            cell.motions.append(motion)
            tree.grid[motion.coord] = cell
            tree.pdf.add(cell, 1.0)
        tree.size += 1

    def _select_motion(self, tree: TreeData) -> Motion:
        cell = tree.pdf.sample(self._rng.uniform01())
        return cell.motions[self._rng.uniformInt(0, len(cell.motions) - 1)]

    def _remove_motion(self, tree: TreeData, motion: Motion) -> None:
        """Remove a motion and its subtree from the tree, its grid and PDF (OMPL's recursion's order)."""
        parent = motion.parent
        if parent is not None:
            parent.children.remove(motion)
        stack = [motion]
        while stack:
            m = stack.pop()
            self._removed += 1
            cell = tree.grid.get(m.coord)
            if cell is not None:
                for i, x in enumerate(cell.motions):
                    if x is m:
                        del cell.motions[i]
                        tree.size -= 1
                        break
                if not cell.motions:
                    tree.pdf.remove(cell)
                    del tree.grid[cell.coord]
                else:
                    tree.pdf.update(cell, 1.0 / len(cell.motions))
            stack.extend(reversed(m.children))
            m.parent = m.root = None
            m.children = []

    def _is_path_valid(self, tree: TreeData, motion: Motion) -> bool:
        mpath = []
        while motion is not None:
            mpath.append(motion)
            motion = motion.parent
        check = self._si.checkMotion
        for m in reversed(mpath):  # from the root
            if not m.valid:
                self._checked += 1
                if check(m.parent.state, m.state):
                    m.valid = True
                else:
                    self._remove_motion(tree, m)
                    return False
        return True

    def _check_solution(self, start: bool, tree: TreeData, other: TreeData, motion: Motion, goal):
        cell = other.grid.get(motion.coord)
        if cell is None or not cell.motions:
            return None
        connect_other = cell.motions[self._rng.uniformInt(0, len(cell.motions) - 1)]
        s_root, g_root = (motion.root, connect_other.root) if start else (connect_other.root, motion.root)
        if not goal.isStartGoalPairValid(s_root.state, g_root.state):
            return None
        s = self._si.allocState()
        self._si.copyState(s, connect_other.state)
        connect = Motion(s, motion, motion.root, coord=connect_other.coord)
        motion.children.append(connect)
        self._add_motion(tree, connect)
        if not (self._is_path_valid(tree, connect) and self._is_path_valid(other, connect_other)):
            return None
        self._connection_point = ((motion.state, connect_other.state) if start
                                  else (connect_other.state, motion.state))
        mpath1 = []
        while motion is not None:
            mpath1.append(motion)
            motion = motion.parent
        mpath2 = []
        while connect_other is not None:
            mpath2.append(connect_other)
            connect_other = connect_other.parent
        if not start:
            mpath1, mpath2 = mpath2, mpath1
        return mpath1[::-1] + mpath2
