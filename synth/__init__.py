"""Verilog emission, the Stratix II (EP2S60) platform and open-tool area/Fmax estimates."""
