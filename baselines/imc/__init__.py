"""The paper's iterative optical-flow motion compensation ("+Ours") around any Method."""
