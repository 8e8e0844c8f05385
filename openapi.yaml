openapi: 3.1.0
info:
  title: homogenizer
  version: 0.1.0
  description: >
    The HTTP job service is not implemented yet (it lands with the service
    issue); this file holds the job schema that the CLI already accepts, so
    that clients can validate against it. No paths are served today.
paths: {}
components:
  schemas:
    Vec3:
      type: array
      items: {type: number}
      minItems: 3
      maxItems: 3
    Material:
      type: object
      additionalProperties: false
      required: [youngs_modulus, poisson_ratio, density]
      properties:
        youngs_modulus: {type: number, exclusiveMinimum: 0, description: Pa}
        poisson_ratio: {type: number, exclusiveMinimum: -1, exclusiveMaximum: 0.5}
        density: {type: number, exclusiveMinimum: 0, description: kg/m3}
    Tets:
      type: array
      items:
        type: array
        items: {type: integer, minimum: 0}
        minItems: 4
        maxItems: 4
    Job:
      type: object
      additionalProperties: false
      required: [fine_mesh]
      properties:
        fine_mesh:
          type: object
          additionalProperties: false
          required: [vertices, tets, materials]
          properties:
            vertices: {type: array, items: {$ref: '#/components/schemas/Vec3'}}
            tets: {$ref: '#/components/schemas/Tets'}
            materials: {type: array, items: {$ref: '#/components/schemas/Material'}, minItems: 1}
            element_materials: {type: array, items: {type: integer, minimum: 0}}
        coarse_mesh:
          type: object
          additionalProperties: false
          required: [vertices, tets]
          properties:
            vertices: {type: array, items: {$ref: '#/components/schemas/Vec3'}}
            tets: {$ref: '#/components/schemas/Tets'}
        coarse_grid:
          type: object
          additionalProperties: false
          required: [cells]
          properties:
            cells: {type: array, items: {type: integer, minimum: 1}, minItems: 3, maxItems: 3}
        fixed:
          type: object
          additionalProperties: false
          properties:
            vertices: {type: array, items: {type: integer, minimum: 0}}
            box:
              type: object
              additionalProperties: false
              required: [min, max]
              properties:
                min: {$ref: '#/components/schemas/Vec3'}
                max: {$ref: '#/components/schemas/Vec3'}
        method:
          type: object
          additionalProperties: false
          properties:
            name: {type: string, enum: [nonlinear-modal, linear-modal, kharevych, average], default: nonlinear-modal}
            modes: {type: integer, minimum: 1, default: 10}
            strain_levels: {type: array, items: {type: number, exclusiveMinimum: 0, maximum: 1}, default: [0.01, 0.1, 0.3]}
            constraint: {type: string, enum: [spd, paper, none], default: spd}
