openapi: 3.1.0
info:
  title: homogenizer
  version: 0.1.0
  description: >
    The homogenizer job service (`homogenizer serve`). Submit the job JSON of
    the CLI; it is validated, committed to the database and run by a worker
    through the same pipeline as `homogenizer run`; the result is the CLI's
    result JSON. Every error is application/problem+json (Problem), including
    431 (more than 100 header fields or 64 KiB of them) and 414 (a request
    target over 8 KiB); only a request head beyond the HTTP parser's own
    bounds (512 fields, 256 KiB) or one that is not HTTP/1.1 gets a bare
    status from it, before any route is matched. With a
    token configured, every /v1 route needs `Authorization: Bearer <token>`.
    Several API nodes may share one (PostgreSQL) database: any node answers
    for any job, whichever worker node runs it.
security:
  - bearer: []
paths:
  /v1/jobs:
    post:
      summary: Submit a job
      operationId: submitJob
      parameters:
        - {$ref: '#/components/parameters/IdempotencyKey'}
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: '#/components/schemas/Job'}
            example: {"fine_mesh": {"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], "tets": [[0, 1, 2, 3], [1, 2, 3, 4]], "materials": [{"youngs_modulus": 1000000.0, "poisson_ratio": 0.3, "density": 1000}], "element_materials": [0, 0]}, "coarse_grid": {"cells": [1, 1, 1]}, "method": {"modes": 2}}
      responses:
        '202':
          description: Accepted and queued (committed to the database).
          headers:
            Location: {description: '/v1/jobs/{id}', schema: {type: string}}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/JobStatus'}
          links:
            GetJob: {operationId: getJob, parameters: {id: '$response.body#/id'}}
            GetResult: {operationId: getResult, parameters: {id: '$response.body#/id'}}
            JobEvents: {operationId: jobEvents, parameters: {id: '$response.body#/id'}}
            CancelJob: {operationId: cancelJob, parameters: {id: '$response.body#/id'}}
        '200':
          description: A repeated Idempotency-Key; the job it created.
          headers:
            Location: {description: '/v1/jobs/{id}', schema: {type: string}}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/JobStatus'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '408':
          description: The body did not arrive within --body-timeout.
          content:
            application/problem+json:
              schema: {$ref: '#/components/schemas/Problem'}
        '413': {$ref: '#/components/responses/TooLarge'}
        '415': {$ref: '#/components/responses/Problem'}
        '422': {$ref: '#/components/responses/Invalid'}
        '429':
          description: The queue is full.
          headers:
            Retry-After: {description: seconds, schema: {type: integer}}
          content:
            application/problem+json:
              schema: {$ref: '#/components/schemas/Problem'}
        '503': {$ref: '#/components/responses/Problem'}
    get:
      summary: List jobs, newest first
      operationId: listJobs
      parameters:
        - {name: status, in: query, schema: {$ref: '#/components/schemas/Status'}}
        - {name: limit, in: query, schema: {type: integer, minimum: 1, maximum: 100, default: 20}}
        - {name: cursor, in: query, description: next_cursor of the previous page, schema: {type: string, pattern: '^(j[1-9][0-9]{0,17})?$'}}
      responses:
        '200':
          description: A page of jobs.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/JobList'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
  /v1/jobs/{id}:
    parameters:
      - {$ref: '#/components/parameters/JobId'}
    get:
      summary: A job's status
      operationId: getJob
      responses:
        '200':
          description: The job.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/JobStatus'}
          links:
            GetResult: {operationId: getResult, parameters: {id: '$response.body#/id'}}
            CancelJob: {operationId: cancelJob, parameters: {id: '$response.body#/id'}}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}
    delete:
      summary: Cancel a queued or running job
      operationId: cancelJob
      responses:
        '200':
          description: The queued job is cancelled.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/JobStatus'}
        '202':
          description: The running job is asked to stop (cancel_requested); it ends as cancelled shortly.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/JobStatus'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}
        '409': {$ref: '#/components/responses/Conflict'}
  /v1/jobs/{id}/result:
    parameters:
      - {$ref: '#/components/parameters/JobId'}
    get:
      summary: The result of a succeeded job (the CLI's result JSON)
      operationId: getResult
      responses:
        '200':
          description: The result.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Result'}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}
        '409': {$ref: '#/components/responses/Conflict'}
  /v1/jobs/{id}/events:
    parameters:
      - {$ref: '#/components/parameters/JobId'}
    get:
      summary: Server-sent events of the job
      description: >
        `event: job` (data: JobStatus) first and at every status change;
        `event: progress` (data: ProgressEvent) while it runs. The stream
        ends after the job event of a finished job.
      operationId: jobEvents
      responses:
        '200':
          description: An event stream; each event as its fields (data is JSON text, see above).
          content:
            text/event-stream:
              schema:
                type: object
                required: [event, data]
                properties:
                  event: {enum: [job, progress]}
                  data: {type: string, contentMediaType: application/json}
        '400': {$ref: '#/components/responses/BadRequest'}
        '401': {$ref: '#/components/responses/Unauthorized'}
        '404': {$ref: '#/components/responses/NotFound'}
  /healthz:
    get:
      summary: Liveness
      operationId: healthz
      security: []
      responses:
        '200':
          description: The process serves.
          content:
            application/json:
              schema: {type: object, required: [status], properties: {status: {const: ok}}}
  /readyz:
    get:
      summary: Readiness (database reachable, not shutting down)
      operationId: readyz
      security: []
      responses:
        '200':
          description: Ready.
          content:
            application/json:
              schema: {type: object, required: [status], properties: {status: {const: ready}}}
        '503': {$ref: '#/components/responses/Problem'}
  /metrics:
    get:
      summary: Prometheus metrics (text exposition)
      operationId: metrics
      security: []
      responses:
        '200':
          description: >
            Prometheus text format 0.0.4 (prometheus-client), per node:
            homogenizer_queue_depth, homogenizer_queue_capacity, homogenizer_workers,
            homogenizer_jobs{status},
            homogenizer_stage_duration_seconds{stage} (histogram),
            homogenizer_job_failures_total{code}, homogenizer_jobs_finished_total{status},
            homogenizer_submissions_total, homogenizer_queue_full_total,
            homogenizer_jobs_taken_back_total{outcome}, homogenizer_lease_lost_total,
            homogenizer_http_requests_total{route,status}. A labelled family
            appears once it has a series (no failures yet: no
            homogenizer_job_failures_total).
          content:
            text/plain:
              schema: {type: string}
components:
  securitySchemes:
    bearer: {type: http, scheme: bearer}
  parameters:
    JobId:
      name: id
      in: path
      required: true
      schema: {type: string, format: uuid}
    IdempotencyKey:
      name: Idempotency-Key
      in: header
      required: false
      description: A repeated key with the same body returns the job it created (200) instead of a new one; with a different body it is refused (422, type /problems/idempotency-key-reused).
      schema: {type: string, minLength: 1, maxLength: 200}
  responses:
    Problem:
      description: A problem.
      content:
        application/problem+json:
          schema: {$ref: '#/components/schemas/Problem'}
    BadRequest:
      description: Malformed request (the job does not parse, is not exactly one JSON object, or has an array where the format has an object; bad id, also one that is not UTF-8; bad query parameter).
      content:
        application/problem+json:
          schema: {$ref: '#/components/schemas/Problem'}
    Unauthorized:
      description: Missing or wrong bearer token.
      content:
        application/problem+json:
          schema: {$ref: '#/components/schemas/Problem'}
    NotFound:
      description: No such job.
      content:
        application/problem+json:
          schema: {$ref: '#/components/schemas/Problem'}
    Conflict:
      description: The job is not in a state that allows this (no result yet, already finished).
      content:
        application/problem+json:
          schema: {$ref: '#/components/schemas/Problem'}
    TooLarge:
      description: The body exceeds --max-body-bytes.
      content:
        application/problem+json:
          schema: {$ref: '#/components/schemas/Problem'}
    Invalid:
      description: The job parses but does not validate (every problem listed), or exceeds --max-elements or --max-result-mb (the problem names the estimate and the limit).
      content:
        application/problem+json:
          schema: {$ref: '#/components/schemas/Problem'}
  schemas:
    Problem:
      type: object
      description: RFC 9457 problem details.
      required: [type, title, status, detail]
      properties:
        type: {type: string, description: '/problems/<kind>'}
        title: {type: string}
        status: {type: integer, minimum: 400, maximum: 599}
        detail: {type: string}
        errors:
          type: array
          description: Every problem of an invalid job.
          items:
            type: object
            additionalProperties: false
            required: [field, message]
            properties:
              field: {type: string, description: 'JSON path, e.g. fine_mesh.tets[12]'}
              message: {type: string}
    FieldProblem:
      type: object
      additionalProperties: false
      required: [field, message]
      properties:
        field: {type: string}
        message: {type: string}
    Status:
      type: string
      enum: [queued, running, succeeded, failed, cancelled]
    Timestamp: {type: string, format: date-time}
    NullableTimestamp: {type: [string, 'null'], format: date-time}
    JobStatus:
      type: object
      additionalProperties: false
      required: [id, status, stage, progress, attempts, cancel_requested, worker, created_at, started_at, finished_at, updated_at, error, timings, warnings]
      properties:
        id: {type: string, format: uuid}
        status: {$ref: '#/components/schemas/Status'}
        stage: {type: [string, 'null'], description: 'fem, modes, derivatives, overlaps, transfer, fit, correction'}
        progress: {type: number, minimum: 0, maximum: 1, description: fraction of the current stage}
        attempts: {type: integer, minimum: 0, description: 'runs started (a worker that dies loses its lease and the job is queued again; a clean shutdown does not count)'}
        cancel_requested: {type: boolean}
        worker: {type: [string, 'null'], description: 'the worker (<node>/w<i>) that holds the running job, or last held it; null before the first run'}
        created_at: {$ref: '#/components/schemas/Timestamp'}
        started_at: {$ref: '#/components/schemas/NullableTimestamp'}
        finished_at: {$ref: '#/components/schemas/NullableTimestamp'}
        updated_at: {$ref: '#/components/schemas/Timestamp'}
        error:
          oneOf:
            - type: 'null'
            - type: object
              additionalProperties: false
              required: [code, message]
              properties:
                code: {type: string, enum: [cancelled, fine_model, modal_analysis, homogenization, correction, too_many_attempts, invalid_job, internal, result_too_large, result_not_stored, time_limit]}
                message: {type: string}
        timings:
          type: object
          additionalProperties: false
          required: [queued_s, run_s, stages]
          properties:
            queued_s: {type: [number, 'null']}
            run_s: {type: [number, 'null']}
            stages:
              oneOf:
                - type: 'null'
                - $ref: '#/components/schemas/Timings'
        warnings: {type: array, items: {$ref: '#/components/schemas/FieldProblem'}}
    JobList:
      type: object
      additionalProperties: false
      required: [jobs, next_cursor]
      properties:
        jobs: {type: array, items: {$ref: '#/components/schemas/JobStatus'}}
        next_cursor: {type: [string, 'null']}
    ProgressEvent:
      type: object
      additionalProperties: false
      required: [stage, progress]
      properties:
        stage: {type: string}
        progress: {type: number, minimum: 0, maximum: 1}
    Timings:
      type: object
      additionalProperties: false
      required: [fem, modes, derivatives, transfer, overlaps, fit, total]
      properties:
        fem: {type: number}
        modes: {type: number}
        derivatives: {type: number}
        transfer: {type: number}
        overlaps: {type: number}
        fit: {type: number}
        correction: {type: number, description: the global spectral correction (0 when none ran)}
        total: {type: number}
    Matrix6:
      type: array
      minItems: 6
      maxItems: 6
      items: {type: array, minItems: 6, maxItems: 6, items: {type: number}}
    Result:
      type: object
      description: The CLI's result JSON (`homogenizer run`), byte for byte.
      additionalProperties: false
      required: [coarse_mesh, elements, modes, timings_s, warnings, diagnostics]
      properties:
        coarse_mesh:
          type: object
          additionalProperties: false
          required: [vertices, tets]
          properties:
            vertices: {type: array, items: {$ref: '#/components/schemas/Vec3'}}
            tets: {$ref: '#/components/schemas/Tets'}
        elements:
          type: array
          description: One per coarse tet, in input order.
          items:
            type: object
            additionalProperties: false
            required: [elasticity, density, fit]
            properties:
              elasticity: {$ref: '#/components/schemas/Matrix6'}
              density: {type: number}
              fit: {type: object, description: the per-element fit report (residuals, ranks, constraint)}
        modes:
          type: object
          additionalProperties: false
          required: [eigenvalues, frequencies_hz]
          properties:
            eigenvalues: {type: array, items: {type: number}}
            frequencies_hz: {type: array, items: {type: number}}
        timings_s: {$ref: '#/components/schemas/Timings'}
        warnings: {type: array, items: {type: string}}
        diagnostics:
          type: object
          required: [method, cache_hit, cache_key]
          properties:
            method: {type: string}
            cache_hit: {type: boolean}
            cache_key: {type: string}
            material_pieces:
              type: object
              description: "coarse elements through which two parts of the fine body pass that are not joined inside the element (one linear field ties them: stiffer than the fine body); warned from 0.1 % of the material detached"
              properties:
                split_elements: {type: integer, minimum: 0}
                max_pieces: {type: integer, minimum: 0}
                detached_share: {type: number, minimum: 0, maximum: 1}
                first: {type: array, items: {type: integer, minimum: 0}}
            virtual_nodes:
              type: object
              description: "method.virtual_nodes: the elements split into one copy per piece of their material, and the elements and vertices the copies add (the result's coarse_mesh is the split mesh); absent when nothing split"
              properties:
                split_elements: {type: integer, minimum: 0}
                added_elements: {type: integer, minimum: 0}
                added_vertices: {type: integer, minimum: 0}
            scene_training: {type: object, description: "method.training_set scene: the load case used, its static response's largest strain, the strain levels, every candidate mode with its participation and whether it was selected, and why"}
            plan:
              type: object
              description: "method.target: the target, whether it was met, the chosen candidate's index, the best freq_err max reached and every candidate tried (coarse_cells, coarse_elements, modes, t_h_s, freq_err_mean, freq_err_max, unreliable_pairs, static_err_linear: the linear static response to the validation load case at its probes, coarse vs fine, meets_target, failure)"
              required: [target_freq_err, met, chosen, best_freq_err, candidates]
              properties:
                target_freq_err: {type: number}
                met: {type: boolean}
                chosen: {type: integer, minimum: 0}
                best_freq_err: {type: number}
                candidates: {type: array, items: {type: object}}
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
        items: {type: integer, minimum: 0, maximum: 18446744073709551615}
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
          description: >
            Explicit (vertices, tets, materials) or imported from a file's text
            (format + data [+ files for .veg includes / TetGen's ele]; then
            vertices and tets are absent).
          properties:
            vertices: {type: array, items: {$ref: '#/components/schemas/Vec3'}}
            tets: {$ref: '#/components/schemas/Tets'}
            materials: {type: array, items: {$ref: '#/components/schemas/Material'}, minItems: 1}
            element_materials: {type: array, items: {type: integer, minimum: 0, maximum: 18446744073709551615}}
            format: {type: string, enum: [veg, msh, tetgen]}
            data: {type: string, description: the mesh file's text}
            files: {type: object, additionalProperties: {type: string}, description: "included files by name (never a server path)"}
            group_materials: {type: object, additionalProperties: {type: integer, minimum: 0, maximum: 18446744073709551615}, description: "physical group / region attribute / Vega material name -> index into materials"}
        coarse_mesh:
          type: object
          additionalProperties: false
          properties:
            vertices: {type: array, items: {$ref: '#/components/schemas/Vec3'}}
            tets: {$ref: '#/components/schemas/Tets'}
            format: {type: string, enum: [veg, msh, tetgen]}
            data: {type: string}
            files: {type: object, additionalProperties: {type: string}}
        coarse_grid:
          type: object
          additionalProperties: false
          required: [cells]
          properties:
            cells: {type: array, items: {type: integer, minimum: 1, maximum: 18446744073709551615}, minItems: 3, maxItems: 3}
        fixed:
          type: object
          additionalProperties: false
          properties:
            vertices: {type: array, items: {type: integer, minimum: 0, maximum: 18446744073709551615}}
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
            modes: {type: integer, minimum: 1, maximum: 18446744073709551615, default: 10, description: "non-rigid modes; ignored with max_frequency_hz"}
            max_frequency_hz: {type: number, exclusiveMinimum: 0, description: "every elastic mode up to this frequency instead of a count (at most 64; a band with no mode, or more, fails the job naming this field: CLI exit 2, service code invalid_job); modal methods only"}
            training_set: {type: string, enum: [lowest, scene], default: lowest, description: "scene: the job's load case (scene, else validation) decides: its linear static response (held rotations linearised) joins the training fields, the modes are the ones carrying at least 1 % of it among the lowest modes + 6 (then the lowest), the strain levels are its largest element strain x [1/30, 1/3, 1]; reported in diagnostics.scene_training"}
            target:
              type: object
              additionalProperties: false
              required: [freq_err]
              description: "an accuracy instead of a configuration: the cheapest coarse grid (coarsest first) and mode count (6, 10, 16) whose first 10 fine modes are all within freq_err (MAC-paired above 0.5); needs coarse_grid; reported in diagnostics.plan, with a warning naming the best error when no candidate within the element bound meets it"
              properties:
                freq_err: {type: number, exclusiveMinimum: 0, maximum: 1, description: "largest relative frequency error of the first 10 modes, 0.03 = 3 %"}
            strain_levels: {type: array, items: {type: number, exclusiveMinimum: 0, maximum: 1}, default: [0.01, 0.1, 0.3]}
            constraint: {type: string, enum: [spd, paper, none], default: spd}
            derivative_cutoff: {type: number, minimum: 0, default: 1.0e-6, description: "modal-derivative pairs whose eq.-3 weight λ1²/(λj λk) is below this are skipped"}
            weighting: {type: string, enum: [paper, uniform], default: uniform}
            preset: {type: string, enum: [paper], description: "the paper as written: eq. 3 weights, its constraints, one strain level (0.1), average prior, no harmonic equations, no correction"}
            prior: {type: string, enum: [average, harmonic], default: harmonic, description: the tensor unexcited strain directions fall back to}
            tikhonov: {type: number, minimum: 0, default: 1.0e-4, description: weight of that pull relative to the mean diagonal of an element's normal matrix}
            harmonic_weight: {type: number, minimum: 0, default: 10, description: "weight of KMOD09's 21 bilinear energy equations in each element's fit, relative to the modal samples"}
            virtual_nodes: {type: boolean, default: false, description: "one coarse element per piece of the fine material inside it, on its own copies of the vertices (the virtual node algorithm): an embedded grid no longer ties together parts of the body that pass through one element; the result's coarse_mesh is then the split mesh (coincident vertices)"}
            correction:
              type: object
              additionalProperties: false
              description: "the global correction after the local fits (absent: spectral for the modal methods, none for kharevych, average and the paper constraint)"
              properties:
                kind: {type: string, enum: [none, spectral], default: spectral}
                modes: {type: integer, minimum: 1, maximum: 18446744073709551615, description: fine modes matched (the lowest); default all of method.modes}
                shape_modes: {type: integer, minimum: 1, maximum: 64, description: "fine modes whose Rayleigh quotients the correction matches (the lowest, at least modes); those above method.modes get a shape row only, no eigenvalue row; default the correction's modes (none above method.modes; modes above it only with a mode count and training_set lowest)"}
                basis: {type: string, enum: [tensor, scale], default: tensor}
                regularization: {type: number, exclusiveMinimum: 0, default: 0.01}
                shape_weight: {type: number, minimum: 0, default: 1}
                static_weight: {type: number, minimum: 0, default: 1}
                response_weight: {type: number, minimum: 0, default: 1}
                max_iterations: {type: integer, minimum: 1, maximum: 1000, default: 300, description: "most Gauss-Newton iterations; the loop ends sooner once two steps in a row lower the objective by less than 0.1 % each"}
        validation:
          type: object
          additionalProperties: false
          required: [probes]
          description: an optional load case for validation by simulation (static when duration_s is 0)
          properties:
            gravity: {$ref: '#/components/schemas/Vec3'}
            hold:
              type: object
              additionalProperties: false
              required: [box]
              description: "the fine vertices inside box (inclusive) are held at the prescribed displacement for the initial state; on the coarse mesh, the coarse vertices inside box nearest to a held fine vertex (every one inside where the coarse mesh follows the fine boundary; an embedded grid is held where the body is, not across the empty rest of its face)"
              properties:
                box:
                  type: object
                  additionalProperties: false
                  required: [min, max]
                  properties:
                    min: {$ref: '#/components/schemas/Vec3'}
                    max: {$ref: '#/components/schemas/Vec3'}
                translation: {$ref: '#/components/schemas/Vec3'}
                rotation:
                  type: object
                  additionalProperties: false
                  required: [point, axis, angle_deg]
                  properties:
                    point: {$ref: '#/components/schemas/Vec3'}
                    axis: {$ref: '#/components/schemas/Vec3'}
                    angle_deg: {type: number}
            duration_s: {type: number, minimum: 0, default: 0, description: 'no upper bound in seconds; duration_s / time_step_s must be at most 1e6 steps'}
            time_step_s: {type: number, exclusiveMinimum: 0, default: 0.001}
            rayleigh:
              type: object
              additionalProperties: false
              properties:
                mass: {type: number, minimum: 0}
                stiffness: {type: number, minimum: 0}
            probes: {type: array, items: {$ref: '#/components/schemas/Vec3'}, minItems: 1}
        scene:
          type: object
          additionalProperties: false
          description: the load case the model is made for (method.training_set scene), when it is not the validation one; the validation section's fields, probes optional
          properties:
            gravity: {$ref: '#/components/schemas/Vec3'}
            hold:
              type: object
              additionalProperties: false
              required: [box]
              properties:
                box:
                  type: object
                  additionalProperties: false
                  required: [min, max]
                  properties:
                    min: {$ref: '#/components/schemas/Vec3'}
                    max: {$ref: '#/components/schemas/Vec3'}
                translation: {$ref: '#/components/schemas/Vec3'}
                rotation:
                  type: object
                  additionalProperties: false
                  required: [point, axis, angle_deg]
                  properties:
                    point: {$ref: '#/components/schemas/Vec3'}
                    axis: {$ref: '#/components/schemas/Vec3'}
                    angle_deg: {type: number}
            duration_s: {type: number, minimum: 0, default: 0, description: 'no upper bound in seconds; duration_s / time_step_s must be at most 1e6 steps'}
            time_step_s: {type: number, exclusiveMinimum: 0, default: 0.001}
            rayleigh:
              type: object
              additionalProperties: false
              properties:
                mass: {type: number, minimum: 0}
                stiffness: {type: number, minimum: 0}
            probes: {type: array, items: {$ref: '#/components/schemas/Vec3'}, minItems: 0}
