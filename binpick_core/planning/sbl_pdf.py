"""OMPL's ``ompl::PDF`` (``ompl/datastructures/PDF.h``), ported for the SBL planner (``binpick_core.planning.sbl``): a
weighted sampling structure of its own, kept apart from the planner that draws from it."""

from __future__ import annotations


class PDF:
    """Port of ``ompl::PDF``: a sum tree over weighted elements; ``sample(r)`` for r in [0, 1] returns the
    first element whose cumulative weight reaches r·total; ``remove`` moves the last element into the hole.

    Elements are the objects added; their position is kept in the attribute ``pdf_index`` of the element."""

    __slots__ = ("data", "tree")

    def __init__(self):
        self.data: list = []
        self.tree: list[list[float]] = []

    def __len__(self):
        return len(self.data)

    def clear(self):
        for d in self.data:
            d.pdf_index = -1
        self.data = []
        self.tree = []

    def add(self, d, w: float):
        if w < 0:
            raise ValueError("Weight argument must be a nonnegative value")
        tree = self.tree
        d.pdf_index = len(self.data)
        self.data.append(d)
        if len(self.data) == 1:
            tree.append([w])
            return
        tree[0].append(w)
        i = 1
        while i < len(tree):
            if len(tree[i - 1]) % 2 == 1:
                tree[i].append(w)
            else:
                while i < len(tree):
                    tree[i][-1] += w
                    i += 1
                return
            i += 1
        tree.append([tree[-1][0] + tree[-1][1]])  # a new head

    def sample(self, r: float):
        if not self.data:
            raise ValueError("Cannot sample from an empty PDF")
        if r < 0 or r > 1:
            raise ValueError("Sampling value must be between 0 and 1")
        tree = self.tree
        row = len(tree) - 1
        r *= tree[row][0]
        node = 0
        while row != 0:
            row -= 1
            node <<= 1
            level = tree[row]
            v = level[node]
            if r > v and node + 1 < len(level):  # OMPL reads past the row's end (UB) when rounding leaves
                r -= v                            # r a hair above the left sum at the last node
                node += 1
        return self.data[node]

    def update(self, d, w: float):
        index = d.pdf_index
        tree = self.tree
        change = w - tree[0][index]
        tree[0][index] = w
        index >>= 1
        for row in range(1, len(tree)):
            tree[row][index] += change
            index >>= 1

    def weight(self, d) -> float:
        return self.tree[0][d.pdf_index]

    def remove(self, d):
        data, tree = self.data, self.tree
        if len(data) == 1:
            d.pdf_index = -1
            self.data, self.tree = [], []
            return
        index = d.pdf_index
        d.pdf_index = -1
        leaves = tree[0]
        if index + 1 == len(data):
            weight = leaves[-1]
        else:
            data[index] = data[-1]
            data[index].pdf_index = index
            leaves[index], leaves[-1] = leaves[-1], leaves[index]
            if index + 2 == len(data) and index % 2 == 0:  # index and back() are siblings
                weight = leaves[-1]
            else:
                weight = leaves[index]
                change = weight - leaves[-1]
                parent = index >> 1
                for row in range(1, len(tree)):
                    tree[row][parent] += change
                    parent >>= 1
        data.pop()
        leaves.pop()
        i = 1
        while i < len(tree) and len(tree[i - 1]) > 1:
            if len(tree[i - 1]) % 2 == 0:
                tree[i].pop()
            else:
                while i < len(tree):
                    tree[i][-1] -= weight
                    i += 1
                return
            i += 1
        tree.pop()  # a redundant head
