"""The occgrasp Drake station: models, scenario, diagram, scene generator, pick cycles."""
