"""Train a small GNN of your own on sgpred's scene graphs, with plain PyTorch and PyTorch Geometric.

    python examples/torch_dataset_loop.py [GRAPHS]   (a build-graphs folder; default: generated graphs)

sgpred gives the data (the split, target nodes and labels `sgpred train` uses); the model, the loss
and the loop are the user's. The code below is the loop of docs/api.md ("Your own model"), word for
word (tests/test_docs.py checks both and runs this file).
"""

import sys
import tempfile
from pathlib import Path

import torch
from torch import nn
from torch.utils.data import DataLoader
from torch_geometric.nn import GINEConv

from sgpred.training.dataset import SplitDataset

if len(sys.argv) > 1:
    graphs = Path(sys.argv[1])
else:  # five generated scenes of a synthetic road, in build-graphs' layout
    from sgpred.synth.graphs import make_graphs_folder

    graphs = make_graphs_folder(Path(tempfile.mkdtemp()) / "graphs", scenes=5, frames=40)

train = SplitDataset(graphs, "train")  # single frames; model="recurrent", seq=5 gives sequences
val = SplitDataset(graphs, "val")
loader = DataLoader(train, batch_size=32, shuffle=True, collate_fn=train.collate)


class Net(nn.Module):
    def __init__(self, node_features: int, edge_features: int, hidden: int = 32):
        super().__init__()
        self.embed = nn.Linear(node_features, hidden)
        mlp = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, hidden))
        # an edge (i, j) means i hears j: aggregate the messages of j at i
        self.conv = GINEConv(mlp, edge_dim=edge_features, flow="target_to_source")
        self.head = nn.Linear(2 * hidden, 1)

    def forward(self, batch):
        h = torch.relu(self.embed(batch.x))
        m = torch.relu(self.conv(h, batch.edge_index, batch.edge_attr))
        return self.head(torch.cat([h, m], dim=1)).squeeze(1)


def l1(model, batch):
    """Mean |predicted - true| acceleration (m/s²) over the batch's labelled target nodes."""
    return (model(batch) - batch.y)[batch.target].abs().mean()


torch.manual_seed(0)
model = Net(train[0].num_node_features, train[0].num_edge_features)
optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
val_batch = val.collate([val[i] for i in range(len(val))])
for epoch in range(1, 6):
    model.train()
    for batch in loader:
        optimizer.zero_grad()
        loss = l1(model, batch)
        loss.backward()
        optimizer.step()
    model.eval()
    with torch.no_grad():
        print(f"epoch {epoch}: train L1 {loss.item():.3f}  val L1 {l1(model, val_batch).item():.3f} m/s²")
