"""Task alignments inferred from data: which tasks of different domains should share a task ID
(the open problem of the paper's section 5.1).

A run trained with unique IDs yields a cross-domain task-affinity matrix (`salctl.infer.methods`);
`salctl.infer.matching` turns it into a one-to-one alignment; `salctl.infer.output` writes the
alignment file with its evidence and draws the matrix. docs/alignment-inference.md describes the
methods and what they found on the toy pair and the real domains.
"""
